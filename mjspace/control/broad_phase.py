"""A lower bound of each checked pair's distance, to skip the ``mj_geomDistance`` calls whose answer is known.

``mj_geomDistance(..., distmax, ...)`` returns distmax exactly for a pair farther than distmax
(MuJoCo's documentation), so a pair whose bound exceeds distmax by :data:`MARGIN` needs no call.
Two bounds, both exact in that sense (tests/control/test_clearance_broad_phase.py checks each
against every pair's call at many states):

- bounding spheres (MuJoCo's ``geom_rbound``): :func:`sphere_gaps`, numpy;
- bounding capsules, tighter (the circle: 48 pairs a step within 0.5 m of the bound against 67 by
  the spheres): every checked geom (a sphere, a capsule or a box) lies inside a capsule of its own:
  a sphere is one of zero length; a capsule itself; a box of half extents a >= b, c (any order)
  inside the capsule along its longest axis with half-length a and radius sqrt(b^2 + c^2). Two geoms
  are at least as far apart as their capsules, whose distance is their segments' distance less the
  radii; any other kind of geom gets no bound (-inf: always measured). Compiled with numba
  (:mod:`.broad_phase_kernels`, 4 us for 125 pairs), so only for runs that load numba anyway (the
  compiled evaluator, the default): numba holds about 155 MB (README "Long runs").

MARGIN (1 mm) covers a bound's own rounding (about 1e-15 m for metre-sized geoms; nearly parallel
segments are measured as parallel, off by at most their length times the angle, under 1e-5 rad:
5 um) and MuJoCo's convex solver's tolerance (``opt.ccd_tolerance``, 1e-6 m; measured: a capsule
bound above MuJoCo's distance by 9e-9 m at most), so the skipped calls' answers are exactly distmax.
"""

from __future__ import annotations

import math
from types import ModuleType

import mujoco
import numpy as np

__all__ = ["MARGIN", "bounding_capsules", "sphere_gaps", "kernels"]

MARGIN = 1e-3  # [m] a bound must clear the cut-off by this for a pair to be skipped


def bounding_capsules(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per geom of `m`: the local axis of its bounding capsule (0, 1, 2; -1: a point; -2: no bound),
    its half-length [m] and its radius [m]."""
    axis, half, radius = np.full(m.ngeom, -2), np.zeros(m.ngeom), np.zeros(m.ngeom)
    G = mujoco.mjtGeom
    for g in range(m.ngeom):
        kind, size = int(m.geom_type[g]), m.geom_size[g]
        if kind == G.mjGEOM_SPHERE:
            axis[g], radius[g] = -1, size[0]
        elif kind == G.mjGEOM_CAPSULE:
            axis[g], half[g], radius[g] = 2, size[1], size[0]
        elif kind == G.mjGEOM_BOX:
            k = int(np.argmax(size))
            others = np.delete(size, k)
            axis[g], half[g], radius[g] = k, size[k], math.sqrt(others @ others)
    return axis, half, radius


def sphere_gaps(xpos: np.ndarray, rbound: np.ndarray, g1: np.ndarray, g2: np.ndarray) -> np.ndarray:
    """(P,) [m] each pair's bounding spheres' distance (negative: they overlap): geoms g1[i], g2[i] at
    world positions xpos (ngeom, 3), radii rbound (ngeom,)."""
    return np.linalg.norm(xpos[g1] - xpos[g2], axis=1) - rbound[g1] - rbound[g2]


def kernels() -> ModuleType:
    """The compiled capsule bounds (imports numba on first use)."""
    from . import broad_phase_kernels

    return broad_phase_kernels
