"""The end of a run in bounded memory: the validation and the summary reduce the trace one block
of rows at a time (mjspace.sim.trace.row_blocks); their figures must be those of whole columns,
bit for bit, whatever the block size (max, min and counts are exact, and every per-step figure is
computed row by row). And the heavy libraries are loaded only by the runs that use them."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim import trace
from mjspace.sim.factory import build_simulation
from mjspace.sim.summary import build_summary
from mjspace.sim.trace import Trace
from mjspace.sim.validation import Budgets, validate_trace

WHOLE = 10**9  # a block larger than any trace here: the whole columns at once


@pytest.fixture(scope="module")
def run():
    """A real 0.6 s circle (61 rows), its trace copied into 16-row chunks so that most rows are
    read back from the spool."""
    sc = with_overrides(load_scenario("circle"), **{"trajectory.duration": 0.6})
    sim = build_simulation(sc)
    result = sim.run()
    small = Trace(chunk=16)
    cols = {k: result.trace.array(k) for k in result.trace.columns()}
    for i in range(len(result.trace)):
        small.add(**{k: c[i] for k, c in cols.items()})
    return sim, dataclasses.replace(result, trace=small), cols


def _summary_text(sim, result) -> str:
    s = build_summary(result, sim, {"name": "circle"})
    return json.dumps(s, sort_keys=True)  # every float written with all its digits (repr)


def test_summary_in_blocks_equals_whole_columns(run, monkeypatch):
    sim, result, _ = run
    monkeypatch.setattr(trace, "BLOCK_ROWS", WHOLE)
    whole = _summary_text(sim, result)
    assert '"max_abs_P": null' not in whole and '"rate_max_rad_s": null' not in whole
    for block in (1, 7, 16, 25):
        monkeypatch.setattr(trace, "BLOCK_ROWS", block)
        assert _summary_text(sim, result) == whole, block


def test_validation_in_blocks_equals_whole_columns(run, monkeypatch):
    """Every check, its worst value and step, from a Trace and from plain arrays; budgets tiny enough
    that P and L fail (their note reads the commands in blocks too), and a NaN in one row."""
    _, result, cols = run
    tight = Budgets(P=1e-30, L=1e-30)
    nan = {k: v.copy() for k, v in cols.items()}
    nan["base_twist"][33, 4] = np.nan  # the twist peak and every twist figure become NaN
    nan["momentum_plant"][40, 0] = np.nan

    def checks(rows, budgets=None):
        return [c.to_dict() for c in validate_trace(rows, budgets)]

    monkeypatch.setattr(trace, "BLOCK_ROWS", WHOLE)
    want = [checks(result.trace.rows), checks(result.trace.rows, tight), checks(nan)]
    assert any(c["passed"] is False and c["note"] for c in want[1])
    worst = {c["key"]: (c["value"], c["step"]) for c in want[2]}
    assert worst["P"] == (None, 40) and worst["base_twist"] == (None, 0)  # NaN: the first such step
    for block in (1, 7, 16, 25):
        monkeypatch.setattr(trace, "BLOCK_ROWS", block)
        got = [checks(result.trace.rows), checks(result.trace.rows, tight), checks(nan)]
        assert got == want, block
        assert checks(cols) == want[0]  # plain arrays (an npz, a replayed log): the same figures


def _modules_after(code: str) -> set[str]:
    out = subprocess.run(
        [sys.executable, "-c", code + "\nimport sys; print(' '.join(sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
    )
    return set(out.stdout.split())


def test_heavy_libraries_load_only_when_used():
    """Resident memory (README "Long runs"): scipy.stats (about 45 MB), scipy.optimize and
    scipy.interpolate are not imported by a run that needs none of them, the Rerun SDK and pyarrow
    (about 77 MB) only with the Rerun log, numba (about 155 MB with the compiled kernels) only with
    the compiled evaluator."""
    run_numpy = (
        "from mjspace.scenario.toml_io import load_scenario, with_overrides\n"
        "from mjspace.sim.runner import execute\n"
        "import tempfile\n"
        "sc = with_overrides(load_scenario('circle'), **{'trajectory.duration': 0.05,"
        " 'controller.evaluator': 'numpy'})\n"
        "execute(sc, tempfile.mkdtemp(), mcap=True, rerun=False)"
    )
    mods = _modules_after(run_numpy)
    assert "mujoco" in mods and "mjspace.recorders.mcap_recorder" in mods  # it ran and wrote its MCAP
    heavy = {"scipy.stats", "scipy.optimize", "scipy.interpolate", "rerun", "pyarrow", "numba"}
    assert not heavy & mods, heavy & mods


def test_package_versions_are_the_installed_ones_and_each_call_gets_its_own_dict():
    """Looked up once a process (the lookups cost about 60 ms a run); the figures are importlib's."""
    from importlib import metadata
    import platform

    from mjspace.sim.summary import PACKAGES, package_versions

    first = package_versions()
    assert first["python"] == platform.python_version()
    for p in PACKAGES:
        try:
            assert first[p] == metadata.version(p), p
        except metadata.PackageNotFoundError:
            assert first[p] == "not installed", p
    first["numpy"] = "edited by a caller"
    assert package_versions()["numpy"] == metadata.version("numpy")  # a caller's edit stays its own
