"""The model's drawable geometry and frames, read from MuJoCo's MjModel, shared by the MCAP and
Rerun recorders: geom shapes in their body's frame, body names, site frames."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["GeomShape", "model_shapes", "body_names", "site_frames", "VISIBLE_GEOM_GROUPS"]

VISIBLE_GEOM_GROUPS = (0, 1, 2)  # what MuJoCo's viewer shows by default

# MuJoCo geom types (mjtGeom) drawn; planes, height fields and SDFs are skipped.
_GEOM_KIND = {2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box", 7: "mesh"}


@dataclass
class GeomShape:
    """One drawable MuJoCo geom, in its body's frame."""

    geom_id: int
    body_id: int
    kind: str  # "box" | "sphere" | "ellipsoid" | "capsule" | "cylinder" | "mesh"
    pos: np.ndarray  # (3,) geom origin in the body frame
    quat: np.ndarray  # (4,) [w, x, y, z] geom orientation in the body frame
    size: np.ndarray  # (3,) MuJoCo geom_size: box half sizes; capsule/cylinder (radius, half length)
    rgba: np.ndarray  # (4,) in [0, 1]
    vertices: np.ndarray | None = None  # mesh only: (V, 3) in the geom frame
    faces: np.ndarray | None = None  # mesh only: (F, 3) vertex indices


def body_names(model: Any) -> list[str]:
    """Body names in model order; unnamed bodies become ``body<i>``."""
    import mujoco

    out = []
    for i in range(model.nbody):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i)
        out.append(name if name else f"body{i}")
    return out


def site_frames(model: Any) -> list[tuple[str, int, np.ndarray, np.ndarray]]:
    """Named sites as (name, body id, pos in body frame, quat [w,x,y,z] in body frame)."""
    import mujoco

    out = []
    for i in range(model.nsite):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i)
        if name:
            out.append((name, int(model.site_bodyid[i]), model.site_pos[i].copy(), model.site_quat[i].copy()))
    return out


def model_shapes(model: Any, groups: tuple[int, ...] = VISIBLE_GEOM_GROUPS) -> list[GeomShape]:
    """The model's drawable geoms (type, size, pose in body frame, colour), read from MjModel.

    Colour: the material's rgba when the geom has a material, else geom_rgba. Geoms with
    alpha 0, outside ``groups``, or of a type with no finite shape (plane, hfield, sdf)
    are left out.
    """
    shapes = []
    for g in range(model.ngeom):
        kind = _GEOM_KIND.get(int(model.geom_type[g]))
        if kind is None or int(model.geom_group[g]) not in groups:
            continue
        matid = int(model.geom_matid[g])
        rgba = np.array(model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g], dtype=float)
        if rgba[3] <= 0.0:
            continue
        verts = faces = None
        if kind == "mesh":
            mid = int(model.geom_dataid[g])
            va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
            fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
            verts = np.array(model.mesh_vert[va : va + vn], dtype=float)
            faces = np.array(model.mesh_face[fa : fa + fn], dtype=np.int64)
        shapes.append(
            GeomShape(
                geom_id=g,
                body_id=int(model.geom_bodyid[g]),
                kind=kind,
                pos=np.array(model.geom_pos[g], dtype=float),
                quat=np.array(model.geom_quat[g], dtype=float),
                size=np.array(model.geom_size[g], dtype=float),
                rgba=rgba,
                vertices=verts,
                faces=faces,
            )
        )
    return shapes
