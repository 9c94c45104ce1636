"""Shared fixtures: closed-loop runs are expensive, so each distinct run is made once per session."""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest

from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.runner import execute

_RUNS: dict = {}

# The grasp solver's disk cache (mjspace.model.grasp_cache) in a folder of this session's own, for
# this process and the CLI's subprocesses alike: each pose is solved once in the session, and
# nothing is read from, or left in, the user's cache.
_GRASP_CACHE = tempfile.mkdtemp(prefix="mjspace-tests-cache-")
os.environ["MJSPACE_CACHE_DIR"] = _GRASP_CACHE
os.environ.pop("MJSPACE_NO_CACHE", None)


def pytest_unconfigure(config):
    shutil.rmtree(_GRASP_CACHE, ignore_errors=True)


@pytest.fixture(scope="session")
def run_cached(tmp_path_factory):
    """run_cached(name, **dotted_overrides) -> RunOutcome, made once per distinct argument set."""

    def _run(name: str, **over):
        key = (name, tuple(sorted(over.items())))
        if key not in _RUNS:
            sc = with_overrides(load_scenario(name), **over) if over else load_scenario(name)
            out = tmp_path_factory.mktemp("run")
            _RUNS[key] = execute(sc, out, mcap=False, rerun=False)
        return _RUNS[key]

    return _run


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Compile (or load) the controller's numba kernels once, before any test runs the CLI in a
    subprocess: a first compile inside a subprocess with a timeout would bill it to that test."""
    from mjspace.model.compiled_evaluator import CompiledChainEvaluator
    from mjspace.model.kinematics import ChainModel
    from mjspace.model.momentum import MomentumModel
    from mjspace.robot.description import paper_robot

    ch = ChainModel(paper_robot())
    CompiledChainEvaluator(ch, MomentumModel(ch), 0.5)  # its constructor warms every kernel
