"""How the compiled evaluator's kernels are loaded: all before the loop, none inside it, and LLVM's
pages released afterwards without changing a result.

The loop of every packaged paper-robot run calls the kernels with the argument types warm_up
loaded (a strided array is another numba signature: before, chain_terms was loaded twice, once
for warm_up's strided target position and again in the loop's first step); circle_base_attitude
relaxes from its first steps, so its loop calls the relaxed step's kernels too (the closure error's
rotation vectors, the Farkas check's sums). Releasing LLVM's
pages (compiled_pages) only drops clean file pages: the kernels give bit for bit the same
results afterwards, and a new compile still works (LLVM's pages are read back from the file).
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from numba import njit
from numba.core.registry import CPUDispatcher

from mjspace.control import compiled_supports
from mjspace.model import compiled_evaluator, compiled_kernels, compiled_packing, compiled_terms
from mjspace.model.compiled_evaluator import CompiledChainEvaluator
from mjspace.model.compiled_pages import LLVM_LIBRARY, release_llvm_pages
from mjspace.model.kinematics import ChainModel
from mjspace.model.momentum import MomentumModel
from mjspace.robot.description import paper_robot
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation


def _signatures() -> dict[str, int]:
    """Loaded signatures of every kernel the evaluator and the controller call (module.name -> count)."""
    return {
        f"{mod.__name__}.{name}": len(f.signatures)
        for mod in (compiled_kernels, compiled_terms, compiled_packing, compiled_evaluator, compiled_supports)
        for name, f in vars(mod).items()
        if isinstance(f, CPUDispatcher)
    }


@pytest.mark.parametrize("scenario", ["circle", "sine", "self_motion", "transport", "circle_base_attitude"])
def test_no_kernel_is_loaded_inside_the_loop(scenario):
    sim = build_simulation(with_overrides(load_scenario(scenario), **{"trajectory.duration": 0.1}))
    before = _signatures()
    result = sim.run([])
    assert result.ended == "completed"
    assert _signatures() == before


def _llvm_resident_kb() -> int:
    kb, name = 0, ""
    with open("/proc/self/smaps") as f:
        for line in f:
            parts = line.split()
            if parts and "-" in parts[0] and not parts[0].endswith(":"):
                name = parts[5] if len(parts) > 5 else ""
            elif parts and parts[0] == "Rss:" and name.endswith("/" + LLVM_LIBRARY):
                kb += int(parts[1])
    return kb


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="MADV_PAGEOUT and /proc are Linux's")
def test_llvm_pages_released_and_results_unchanged():
    ch = ChainModel(paper_robot())
    ev = CompiledChainEvaluator(ch, MomentumModel(ch), 0.5)  # warm_up released the pages once
    rng = np.random.default_rng(5)
    th, bp = rng.uniform(-1.0, 1.0, ev.n), rng.uniform(-1.0, 1.0, 3)
    J0, M0 = ev.state(bp, np.eye(3), th).J.copy(), ev.state(bp, np.eye(3), th).M.copy()

    @njit
    def _new_kernel(x):  # a compile after a release: LLVM's pages come back from the file
        return 2.0 * x + 1.0

    assert _new_kernel(3.0) == 7.0
    touched = _llvm_resident_kb()
    assert touched > 1024  # compiling ran LLVM: its pages are resident again
    if release_llvm_pages() == 0:
        pytest.skip("this kernel refuses MADV_PAGEOUT")
    # pages another process maps too stay; this process's own are dropped (measured: 85 MB -> < 1 MB)
    assert _llvm_resident_kb() < touched / 2
    st = ev.state(bp, np.eye(3), th)
    assert np.array_equal(st.J, J0) and np.array_equal(st.M, M0)
    assert _new_kernel(5.0) == 11.0
