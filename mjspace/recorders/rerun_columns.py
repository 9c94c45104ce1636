"""Helpers of the Rerun recorder: the velocity ellipsoid's linear part, the drawing scale, a MuJoCo
geom as a Rerun archetype, component columns built straight from numpy arrays (the
archetypes' per-call conversions cost more than the rest of a step), and the limit plots."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from ..errors import MjspaceError
from ..model.lie import quat_to_mat
from .scene import GeomShape

__all__ = [
    "linear_velocity_ellipsoid",
    "drawn_ellipsoids",
    "nice_scale",
    "FastColumns",
    "Batch",
    "rerun_shape",
    "wxyz_to_xyzw",
    "rgba8",
    "LIMIT_PLOTS",
]

# Issue 15's figures of every run, one Scalars plot each: (entity, view title, series name,
# StepRecord field)
LIMIT_PLOTS = (
    ("plots/limits/base_rotation", "base rotation [rad]", "base rotation since the start [rad]", "base_rotation"),
    ("plots/limits/clearance_min", "closest pair [m]", "closest checked pair [m] (up to 0.5 m)", "clearance_min"),
    (
        "plots/limits/joint_range_margin",
        "joint-range margin [rad]",
        "smallest joint-range margin [rad]",
        "joint_range_margin",
    ),
)


def linear_velocity_ellipsoid(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear-velocity part of the ellipsoid x^T M x <= 1, x = [v; w] (batched over leading axes).

    With w free, the set of reachable v is the projection (shadow) of the 6-D ellipsoid:
    v^T S v <= 1 with S = M_vv - M_vw M_ww^-1 M_wv (the Schur complement; S^-1 is the
    vv block of M^-1). Returns (half sizes (..., 3) = 1/sqrt(eig S) for ascending eigenvalues;
    inf where an eigenvalue is <= 0), and the rotation (..., 3, 3) whose columns are the axes, det +1.
    """
    M = np.asarray(M, dtype=float)
    Mvv, Mvw, Mwv, Mww = M[..., :3, :3], M[..., :3, 3:], M[..., 3:, :3], M[..., 3:, 3:]
    try:
        X = np.linalg.solve(Mww, Mwv)
    except np.linalg.LinAlgError:
        X = np.linalg.pinv(Mww) @ Mwv
    S = Mvv - Mvw @ X
    S = 0.5 * (S + np.swapaxes(S, -1, -2))
    eig, V = np.linalg.eigh(S)
    with np.errstate(divide="ignore", invalid="ignore"):
        half = np.where(eig > 0, 1.0 / np.sqrt(np.where(eig > 0, eig, 1.0)), np.inf)
    sign = np.sign(np.linalg.det(V))
    sign = np.where(sign == 0, 1.0, sign)
    V = V.copy()
    V[..., :, 2] *= sign[..., None]
    return half, V


def drawn_ellipsoids(M: np.ndarray, scale: float, max_drawn: float) -> tuple[np.ndarray, np.ndarray]:
    """Drawn half sizes [m] (scale [m per m/s] times the half axes [m/s], at most max_drawn [m]) and
    rotations of the linear-velocity ellipsoids of a batch of M (n, 6, 6); a non-finite or
    unfactorable M gives a zero ellipsoid."""
    ok = np.all(np.isfinite(M), axis=(1, 2))
    Ms = np.where(ok[:, None, None], M, np.eye(6))
    try:
        half, R = linear_velocity_ellipsoid(Ms)
    except np.linalg.LinAlgError:
        half, R = np.ones((len(M), 3)), np.broadcast_to(np.eye(3), (len(M), 3, 3)).copy()
        ok[:] = False
    drawn = np.minimum(np.nan_to_num(half * scale, nan=0.0, posinf=max_drawn), max_drawn)
    drawn[~ok] = 0.0
    R[~ok] = np.eye(3)
    return drawn, R


def nice_scale(x: float) -> float:
    """Largest value of the 1-2-5 series not above x (x > 0)."""
    e = math.floor(math.log10(x))
    for m in (5.0, 2.0, 1.0):
        if m * 10.0**e <= x:
            return m * 10.0**e
    return 10.0**e


class Batch:
    """A ComponentBatchLike around a ready arrow array."""

    __slots__ = ("_a",)

    def __init__(self, a):
        self._a = a

    def as_arrow_array(self) -> Any:
        return self._a


class FastColumns:
    """Component columns from numpy arrays, skipping the archetypes' per-call conversions.

    The descriptor and arrow type of each (archetype, field) are read once from the
    archetype's own ``columns()``; tests check the result equals the archetype's column.
    """

    def __init__(self) -> None:
        self._proto: dict = {}

    def _lookup(self, arch, field: str, width: int):
        key = (arch.__name__, field, width)
        if key not in self._proto:
            sample = np.zeros((1, width)) if width else np.zeros(1)
            if field in ("quaternion", "quaternions"):
                sample = np.array([[0.0, 0.0, 0.0, 1.0]])
            col = next(iter(arch.columns(**{field: sample})))
            list_type = col.as_arrow_array().type
            self._proto[key] = (col.component_descriptor(), list_type.value_type)
        return self._proto[key]

    def column(self, arch: Any, field: str, data: np.ndarray) -> Any:
        """A column of len(data) rows; data (n, w): one w-vector per row (one instance),
        or for Scalars (n, w): w scalars per row."""
        import pyarrow as pa
        import rerun as rr

        data = np.asarray(data)
        n = data.shape[0]
        w = data.shape[1] if data.ndim > 1 else 1
        desc, vtype = self._lookup(arch, field, w)
        if pa.types.is_fixed_size_list(vtype):
            flat = pa.array(np.ascontiguousarray(data, dtype=np.float32).ravel(), type=vtype.value_type)
            values = pa.FixedSizeListArray.from_arrays(flat, type=vtype)
            offsets = np.arange(n + 1, dtype=np.int32)
        else:  # a primitive per instance (Scalars: w instances per row)
            values = pa.array(np.ascontiguousarray(data, dtype=np.float64).ravel(), type=vtype)
            offsets = np.arange(0, n * w + 1, w, dtype=np.int32)
        return rr.ComponentColumn(desc, Batch(values), offsets=offsets)


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return q[..., [1, 2, 3, 0]]


def rgba8(rgba: npt.ArrayLike) -> list[int]:
    return [int(round(255 * min(max(float(c), 0.0), 1.0))) for c in rgba]


def rerun_shape(s: GeomShape, fill_mode: Any) -> Any:
    """The Rerun archetype drawing one geom in its body frame."""
    import rerun as rr

    color = [rgba8(s.rgba)]
    q = [wxyz_to_xyzw(s.quat)]
    sz = s.size
    if s.kind == "box":
        return rr.Boxes3D(half_sizes=[sz], centers=[s.pos], quaternions=q, colors=color, fill_mode=fill_mode)
    if s.kind in ("sphere", "ellipsoid"):
        half = [sz[0], sz[0], sz[0]] if s.kind == "sphere" else sz
        return rr.Ellipsoids3D(half_sizes=[half], centers=[s.pos], quaternions=q, colors=color, fill_mode=fill_mode)
    if s.kind == "cylinder":
        return rr.Cylinders3D(
            lengths=[2 * sz[1]], radii=[sz[0]], centers=[s.pos], quaternions=q, colors=color, fill_mode=fill_mode
        )
    if s.kind == "capsule":
        # Rerun's capsule runs from its origin along +z; MuJoCo's is centred on the geom origin.
        start = s.pos - quat_to_mat(s.quat) @ np.array([0.0, 0.0, sz[1]])
        return rr.Capsules3D(
            lengths=[2 * sz[1]], radii=[sz[0]], translations=[start], quaternions=q, colors=color, fill_mode=fill_mode
        )
    if s.kind == "mesh":
        verts = np.array([s.pos + quat_to_mat(s.quat) @ v for v in s.vertices])
        return rr.Mesh3D(vertex_positions=verts, triangle_indices=s.faces, albedo_factor=color[0])
    raise MjspaceError(f"cannot draw geom {s.geom_id} of kind {s.kind!r}")
