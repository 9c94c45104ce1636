"""The clearance figures' broad phase (control/broad_phase.py: the compiled bounding capsules of a run
with the compiled evaluator, the bounding spheres of one with the numpy evaluator) against MuJoCo's
own answer for every pair: each bound is below the pair's mj_geomDistance, a pair it skips is one whose call returns
distmax (pairs just inside and outside the cut-off included), and the logs' figures computed with it
(Clearance.closest) are bit for bit those of every pair's distance over a sequence of states."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjspace.control.broad_phase import MARGIN
from mjspace.control.clearance import CLEARANCE_RANGE
from mjspace.model.lie import mat_to_quat, so3_exp
from mjspace.scenario.toml_io import load_scenario, with_overrides
from mjspace.sim.factory import build_simulation

# MuJoCo's distances come from its convex solver, accurate to opt.ccd_tolerance (1e-6 m): a true lower
# bound may exceed the returned distance by that much (measured: 9e-9 m at most over these states).
CCD_TOL = 1e-6  # [m]


@pytest.fixture(
    scope="module",
    params=[(s, e) for s in ("circle", "circle_obstacles", "three_arm_circle") for e in ("compiled", "numpy")],
    ids=lambda p: "-".join(p),
)
def geometry(request):
    """The run's geometry model for the logs' figures, and the plant's qpos at the run's start."""
    name, evaluator = request.param
    sim = build_simulation(with_overrides(load_scenario(name), **{"controller.evaluator": evaluator}))
    sim.reset()
    c = sim._figures_geometry
    assert (c._kernels is not None) == (evaluator == "compiled")  # capsules with numba, else spheres
    return c, sim.plant.data.qpos.copy()


def _random_qpos(c, q0, rng, spread: float) -> np.ndarray:
    """The start pose q0 with the joints moved by up to `spread` rad, the base, target and floating
    obstacles shifted by up to 0.3 m and turned to random attitudes."""
    q = q0.copy()
    q[c._qadr] += rng.uniform(-spread, spread, len(c._qadr))
    for adr in [c._base_adr, c._target_adr, *c._obs_qadr]:
        q[adr : adr + 3] += rng.uniform(-0.3, 0.3, 3)
        q[adr + 3 : adr + 7] = mat_to_quat(so3_exp(rng.normal(size=3)))
    return q


def _every_pair(c, distmax: float, fromto: bool = False):
    out, ft = [], []
    for g1, g2 in c._gg:
        f = np.full(6, np.nan)
        out.append(mujoco.mj_geomDistance(c.m, c.d, g1, g2, distmax, f if fromto else None))
        ft.append(f)
    return np.array(out), np.array(ft)


def test_bounds_are_below_every_pairs_distance(geometry):
    """Over 200 states (joints up to 2 rad from the start, some pairs penetrating), every pair's bound
    is at most its distance from MuJoCo (no cut-off) plus MuJoCo's own solver tolerance."""
    (c, q0), rng = geometry, np.random.default_rng(7)
    worst, near = -np.inf, 0
    for k in range(200):
        c.set_qpos(_random_qpos(c, q0, rng, 2.0 * (k % 4 + 1) / 4))
        true, _ = _every_pair(c, 100.0)
        b = c.bounds()
        worst = max(worst, float(np.max(b - true)))
        near += int(np.sum(np.abs(true - CLEARANCE_RANGE) < 0.05))
    assert worst <= CCD_TOL, worst
    assert near > 100  # many pairs within 5 cm of the cut-off were among them


def test_skipped_pairs_are_those_mujoco_puts_at_distmax(geometry):
    """At each state, with the cut-off at the clearance range and at pairs' own distances shifted by
    up to 2 mm either way (pairs just inside and outside): distances() equals every pair's call bit
    for bit, and each pair within() leaves out gets distmax and an all-zero fromto from MuJoCo (what
    the rows leave in a skipped pair's witness points)."""
    (c, q0), rng = geometry, np.random.default_rng(11)
    skipped = 0
    for _ in range(60):
        c.set_qpos(_random_qpos(c, q0, rng, 1.5))
        true, _ = _every_pair(c, 100.0)
        picks = rng.choice(len(true), 3, replace=False)
        cuts = [CLEARANCE_RANGE] + [max(true[j], 1e-3) + s for j in picks for s in (-2e-3, -MARGIN, 0.0, 5e-4, 2e-3)]
        for distmax in cuts:
            full, ft = _every_pair(c, distmax, fromto=True)
            assert c.distances(distmax).tobytes() == full.tobytes()
            out = ~c.within(distmax)
            assert np.all(full[out] == distmax) and np.all(ft[out] == 0.0)
            skipped += int(out.sum())
    assert skipped > 1000  # the bound does skip pairs


def test_closest_is_the_figures_of_every_pairs_distance(geometry):
    """Along a random walk of 300 states (and once with a cut-off no pair is inside), Clearance.closest
    gives bit for bit np.minimum(low, d), np.argmin(d) and d[argmin] of every pair's distance d."""
    (c, q), rng = geometry, np.random.default_rng(3)
    for distmax in (CLEARANCE_RANGE, 1e-4):
        low = mine = None
        for _ in range(300):
            q = q.copy()
            q[c._qadr] += rng.normal(0.0, 0.03, len(c._qadr))
            c.set_qpos(q)
            d, _ = _every_pair(c, distmax)
            low = d if low is None else np.minimum(low, d)
            mine, i, v = c.closest(distmax, mine)
            assert mine.tobytes() == low.tobytes()
            assert i == int(np.argmin(d)) and v == d[i]
