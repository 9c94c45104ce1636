"""The first warm-up in two processes (mjspace.model.compiled_warmup): on a cold numba cache the
terms kernel is compiled by a helper process and loaded by the warm-up, not compiled twice; a
finished warm-up is recorded and starts no helper again; a helper that fails leaves the compile to
the warm-up. The fast cases run in this process, whose kernels are loaded already (tests/conftest.py).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers_model import chain

from mjspace.model import compiled_warmup
from mjspace.model.compiled_evaluator import CompiledChainEvaluator
from mjspace.model.momentum import MomentumModel

COLD_WARM_UP = """
import json
import numpy as np
from mjspace.model import compiled_packing as cp, compiled_warmup as cw
from mjspace.model.compiled_evaluator import CompiledChainEvaluator
from mjspace.model.kinematics import ChainModel
from mjspace.model.momentum import MomentumModel
from mjspace.robot.description import paper_robot

ch = ChainModel(paper_robot())
CompiledChainEvaluator(ch, MomentumModel(ch), np.full(ch.n, 0.5))
count = lambda c: sum(c.values())
print(json.dumps({
    "terms_loaded": count(cp.chain_terms_packed.stats.cache_hits),
    "terms_compiled": count(cp.chain_terms_packed.stats.cache_misses),
    "state_compiled": count(cp.chain_state_packed.stats.cache_misses),
    "recorded": cw.record_path().exists(),
    "helper_again": cw.start_helper() is not None,
}))
"""


def _evaluator() -> CompiledChainEvaluator:
    ch = chain()
    return CompiledChainEvaluator(ch, MomentumModel(ch), np.full(ch.n, 0.5))


@pytest.fixture
def fresh_record(tmp_path, monkeypatch):
    monkeypatch.setenv("MJSPACE_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("MJSPACE_NO_CACHE", raising=False)
    assert not compiled_warmup.record_path().exists()
    return compiled_warmup.record_path()


@pytest.mark.slow
def test_a_cold_cache_compiles_the_terms_kernel_once_in_a_helper(tmp_path):
    """A new process on an empty numba cache (about 30 s): it compiles its own half and loads the
    terms kernel the helper compiled; then the warm-up is recorded and no helper starts again."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "MJSPACE_CACHE_DIR": str(tmp_path / "mjspace")}
    env.pop("MJSPACE_NO_CACHE", None)
    done = subprocess.run([sys.executable, "-c", COLD_WARM_UP], env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    r = json.loads(done.stdout.strip().splitlines()[-1])
    assert r["state_compiled"] >= 1  # the cache was cold: this process compiled its half
    assert r["terms_loaded"] >= 1 and r["terms_compiled"] == 0  # the helper's kernel, loaded
    assert r["recorded"] and not r["helper_again"]


def _watch_helpers(monkeypatch) -> list:
    """What start_helper returns at each warm-up, kept in the list returned."""
    started: list = []
    start = compiled_warmup.start_helper

    def watched():
        helper = start()
        started.append(helper)
        return helper

    monkeypatch.setattr(compiled_warmup, "start_helper", watched)
    return started


def test_a_failed_helper_leaves_the_compile_to_the_warm_up(fresh_record, monkeypatch):
    monkeypatch.setattr(compiled_warmup, "HELPER_COMMAND", [sys.executable, "-c", "raise SystemExit(3)"])
    started = _watch_helpers(monkeypatch)
    _evaluator()  # no error: the terms kernel loaded (or compiled) here
    assert started[0] is not None and started[0].returncode == 3
    assert fresh_record.exists()


def test_a_recorded_warm_up_starts_no_helper(fresh_record, monkeypatch):
    compiled_warmup.mark_warm()
    monkeypatch.setattr(compiled_warmup, "HELPER_COMMAND", [sys.executable, "-c", "raise SystemExit(3)"])
    started = _watch_helpers(monkeypatch)
    _evaluator()
    assert started == [None]


def test_without_mjspace_s_cache_no_helper_starts(monkeypatch):
    monkeypatch.setenv("MJSPACE_NO_CACHE", "1")
    assert compiled_warmup.record_path() is None
    assert compiled_warmup.start_helper() is None
    compiled_warmup.mark_warm()  # (nothing to write, no error)
