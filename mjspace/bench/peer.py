"""The peer the control step is compared with: one mink differential-IK step on the same model
(two FrameTasks, a PostureTask, a 0.5 rad/s VelocityLimit, daqp through qpsolvers), if mink is
installed (``pip install 'mjspace[peer]'``)."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["mink_step"]


def mink_step() -> tuple[Callable[[object], object] | None, dict | None, str | None]:
    """One mink differential-IK step on the same model, from the circle's start, as a callable
    (its argument ignored): (step, {"solver", "version"}, None), or (None, None, reason) if mink is
    missing or fails. The step is called 30 times here (warm)."""
    try:
        import mink
    except Exception as exc:
        return None, None, f"mink not installed ({type(exc).__name__}: {exc}); pip install 'mjspace[peer]'"
    try:
        import mujoco

        from ..scenario.toml_io import load_scenario
        from ..sim.factory import build_simulation
        from ..sim.plant import DEFAULT_MODEL

        m = mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL))
        sim = build_simulation(load_scenario("circle"))  # its start: the measured state
        sim.reset()
        q = sim.plant.data.qpos.copy()
        cfg = mink.Configuration(m)
        cfg.update(q)
        tasks = [mink.FrameTask(f"{a}/ee", "site", position_cost=1.0, orientation_cost=1.0) for a in ("left", "right")]
        for tk, a in zip(tasks, ("left", "right")):
            tk.set_target(cfg.get_transform_frame_to_world(f"{a}/ee", "site"))
        posture = mink.PostureTask(m, cost=1e-2)
        posture.set_target_from_configuration(cfg)
        limit = mink.VelocityLimit(m, {name: 0.5 for name in sim.robot.joint_names()})
        import qpsolvers

        solver = "daqp" if "daqp" in qpsolvers.available_solvers else qpsolvers.available_solvers[0]

        def step(_item: object = None):
            cfg.update(q)  # measured state in, like our step
            return mink.solve_ik(cfg, [*tasks, posture], 0.01, solver, limits=[limit])

        for _ in range(30):
            step()
        return step, {"solver": solver, "version": getattr(mink, "__version__", None)}, None
    except Exception as exc:
        return None, None, f"mink step failed: {type(exc).__name__}: {exc}"
