"""`mjspace model`: the MJCF and the analytical model held against each other, briefly.

The full agreement study lives in tests/model/test_model_vs_mujoco.py; this is the quick check a
user runs after editing the robot data or loading another MJCF.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from ..model.kinematics import ChainModel
from ..model.lie import quat_to_mat
from ..model.momentum import MomentumModel
from ..robot.schema import RobotDescription
from .mjcf_reader import load_robot
from .plant import DEFAULT_MODEL, Plant

__all__ = ["model_report"]

FK_TOL = 1e-12  # [m], entries of rotation matrices
MOMENTUM_TOL = 1e-9  # relative


def model_report(
    model_path: Path | None = None, n_states: int = 20, seed: int = 0, robot: RobotDescription | None = None
) -> tuple[str, bool]:
    """The MJCF at `model_path` (default: the paper's) held against `robot`'s analytical model
    (default: the file's robot, mjcf_reader.load_robot) at n_states random states: the report text
    and whether every check passed."""
    if robot is None:
        robot, model_path = load_robot(mjcf=model_path or DEFAULT_MODEL)
    plant = Plant(robot, model_path or DEFAULT_MODEL)
    chain = ChainModel(robot)
    mom = MomentumModel(chain, include_target=False)
    m, d = plant.model, plant.data
    rng = np.random.default_rng(seed)
    fk_err, mom_err = 0.0, 0.0
    for _ in range(n_states):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        pb, th = rng.normal(size=3), rng.uniform(-np.pi, np.pi, chain.n)
        plant.reset(th, np.array([5.0, 0, 0]), base_pos=pb, base_quat=q)
        d.qvel[plant.base_dof : plant.base_dof + 6] = rng.normal(size=6)
        d.qvel[plant.joint_dof] = rng.normal(size=chain.n)
        d.qvel[plant.target_dof : plant.target_dof + 6] = 0.0
        mujoco.mj_forward(m, d)
        st = plant.state()
        kin = chain.fk1(pb, quat_to_mat(q), th)
        for k, sid in enumerate(plant.ee_sites):
            fk_err = max(
                fk_err,
                np.abs(d.site_xpos[sid] - kin.ee_p[0, k]).max(),
                np.abs(d.site_xmat[sid].reshape(3, 3) - kin.ee_R[0, k]).max(),
            )
        # Robot without the (resting) target: compare with MuJoCo's base subtree about its COM.
        mujoco.mj_subtreeVel(m, d)
        b = plant.base_body
        h_mj = np.concatenate([m.body_subtreemass[b] * d.subtree_linvel[b], d.subtree_angmom[b]])
        mm = mom.matrices(kin, point=d.subtree_com[b][None])
        h = mm.H_b[0] @ st.base_twist + mm.H_m[0] @ st.thetadot
        mom_err = max(mom_err, float(np.linalg.norm(h - h_mj) / np.linalg.norm(h_mj)))
    ok = fk_err <= FK_TOL and mom_err <= MOMENTUM_TOL
    lines = [
        f"model: {plant.model_path} (sha256 {plant.model_hash})",
        f"bodies {m.nbody}, joints {m.njnt}, dofs {m.nv}, actuators {m.nu}, welds {m.neq}; "
        f"timestep {m.opt.timestep} s, integrator {mujoco.mjtIntegrator(m.opt.integrator).name}",
        f"total mass {plant.total_mass:.6g} kg (robot data: {robot.total_mass:.6g} kg)",
        f"{n_states} random states: end-effector poses max error {fk_err:.2e} (budget {FK_TOL:g}); "
        f"momentum relative error {mom_err:.2e} (budget {MOMENTUM_TOL:g})",
        f"verdict: {'agree' if ok else 'DISAGREE'}",
    ]
    return "\n".join(lines), ok
