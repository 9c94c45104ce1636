"""The grasp solver's disk cache (mjspace.model.grasp_cache): an entry read back is the solver's
result bit for bit, every input and the code and libraries under it are in the key, and a cache
that cannot be read or written costs a solve, never a run.

Each test has its own cache folder (the suite's own is set in tests/conftest.py) and clears the
solver's in-process cache, so that every call below either solves or reads the disk.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers_model import chain

from mjspace.errors import UnreachableError
from mjspace.model import grasp_cache, ik
from mjspace.model import kinematics as kinematics_module

TARGET = (2.0, 0.1, 0.05)
FAST = {"n_seeds": 8}  # 17 seeds an arm: the solver's every path at a tenth of its cost


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("MJSPACE_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("MJSPACE_NO_CACHE", raising=False)
    ik._CACHE.clear()
    yield tmp_path / "grasps"
    ik._CACHE.clear()


def _no_solver(monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("solved, where the cache holds the entry")

    monkeypatch.setattr(ik, "_solve_arms", refuse)


def test_a_kept_grasp_is_the_solved_one_bit_for_bit(cache, monkeypatch):
    solved = [ik.grasp_configuration(chain(), TARGET, branch=b, **FAST) for b in (0, 1)]
    assert len(list(cache.glob("*.npz"))) == 1  # one entry: every arm's minima, for any branch
    ik._CACHE.clear()
    _no_solver(monkeypatch)
    for b, (theta, res) in enumerate(solved):
        kept, kept_res = ik.grasp_configuration(chain(), TARGET, branch=b, **FAST)
        assert np.array_equal(kept, theta) and kept_res == res


def test_without_the_cache_nothing_is_written(cache, monkeypatch):
    monkeypatch.setenv("MJSPACE_NO_CACHE", "1")
    assert grasp_cache.cache_dir() is None
    ik.grasp_configuration(chain(), TARGET, **FAST)
    assert not cache.exists()


def test_the_key_holds_every_input():
    base = ("robot", (2.0, 0.1, 0.05), (1.0, 0.0, 0.0, 0.0), 8, 150, 0)
    keys = {grasp_cache.entry_key(*base)}
    changed = [
        ("other robot", *base[1:]),
        (base[0], (2.0, 0.1, float(np.nextafter(0.05, 1.0))), *base[2:]),  # the last bit of a coordinate
        (*base[:2], (0.0, 1.0, 0.0, 0.0), *base[3:]),
        (*base[:3], 9, *base[4:]),
        (*base[:4], 151, base[5]),
        (*base[:5], 1),
    ]
    for args in changed:
        keys.add(grasp_cache.entry_key(*args))
    assert len(keys) == 1 + len(changed)


def test_the_key_holds_the_code_and_numpy(tmp_path, monkeypatch):
    """A change to a byte of the solver's modules, or numpy's version, makes another key."""
    environment = grasp_cache._environment.__wrapped__  # (the cached function, uncached)
    before = environment()
    edited = tmp_path / "kinematics.py"
    edited.write_bytes(Path(kinematics_module.__file__).read_bytes() + b"\n")
    monkeypatch.setattr(kinematics_module, "__file__", str(edited))
    assert environment() != before
    monkeypatch.undo()
    assert environment() == before
    monkeypatch.setattr(np, "__version__", np.__version__ + ".x")
    assert environment() != before


def test_an_unreadable_entry_is_solved_again(cache, monkeypatch):
    theta, _ = ik.grasp_configuration(chain(), TARGET, **FAST)
    (entry,) = cache.glob("*.npz")
    for damaged in (b"", b"not a zip file", entry.read_bytes()[:100]):
        entry.write_bytes(damaged)
        ik._CACHE.clear()
        again, _ = ik.grasp_configuration(chain(), TARGET, **FAST)
        assert np.array_equal(again, theta)
        assert grasp_cache.load(entry.stem, chain().arm_joints) is not None  # written again, whole


def test_an_entry_of_another_shape_is_not_used(cache):
    theta, _ = ik.grasp_configuration(chain(), TARGET, **FAST)
    (entry,) = cache.glob("*.npz")
    assert grasp_cache.load(entry.stem, [6, 7]) is None  # (an arm of 6 joints: not this robot's entry)


def test_a_folder_that_cannot_be_written_costs_a_solve(tmp_path, monkeypatch):
    blocker = tmp_path / "a file"
    blocker.write_text("")
    monkeypatch.setenv("MJSPACE_CACHE_DIR", str(blocker))  # grasps/ cannot be made under a file
    monkeypatch.delenv("MJSPACE_NO_CACHE", raising=False)
    ik._CACHE.clear()
    theta, res = ik.grasp_configuration(chain(), TARGET, **FAST)
    assert res <= ik.RESIDUAL_TOL and theta.shape == (14,)
    ik._CACHE.clear()


def test_an_unreachable_arm_is_kept_with_its_reason(cache, monkeypatch):
    with pytest.raises(UnreachableError) as solved:
        ik.grasp_configuration(chain(), (2.0, 2.5, 0.0), **FAST)  # the right arm does not reach
    ik._CACHE.clear()
    _no_solver(monkeypatch)
    with pytest.raises(UnreachableError) as kept:
        ik.grasp_configuration(chain(), (2.0, 2.5, 0.0), **FAST)
    assert str(kept.value) == str(solved.value) and "'right'" in str(kept.value)


def test_without_a_home_there_is_no_cache_and_the_run_goes_on(monkeypatch):
    """No MJSPACE_CACHE_DIR, no XDG_CACHE_HOME and no home directory (a bare container): no cache."""
    for var in ("MJSPACE_CACHE_DIR", "XDG_CACHE_HOME", "MJSPACE_NO_CACHE"):
        monkeypatch.delenv(var, raising=False)

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    assert grasp_cache.cache_dir() is None
    ik._CACHE.clear()
    theta, res = ik.grasp_configuration(chain(), TARGET, **FAST)
    assert res <= ik.RESIDUAL_TOL and theta.shape == (14,)
    ik._CACHE.clear()
