"""``mjspace bench``: how fast the controller is, in one run, on this machine.

Measured, with time.perf_counter_ns, over the states of a short closed-loop run of the
paper's circle (QP, m^s): each number is a median (and p95) over many samples, because
the machine is shared and noisy; compare ratios, not absolute numbers, across machines.

- control step: measured state -> joint-rate command (TaskModel.terms + controller), split
  into the model (kinematics, momentum, J, G, pose error, M: terms without the gradient),
  the exact gradient, and the QP (the problems it builds, its solves, the command); with the
  default solver (OSQP) and with DAQP; on the scenario's evaluator (compiled by default, where
  the kinematics entry of the profile includes M), and on the numpy evaluator beside it
  (``*_numpy_evaluator_*``, with the default solver).
- reference step: the same step with the paper's 42 sequential central differences
  (``gradient = "reference"``); ``speedup`` = reference / fast, same solver.
- the QP controller with OSQP and with DAQP on the same sequence of task terms, each
  warm-started along it (:mod:`.solver_compare`): ``osqp_solve_median_us`` etc. (the QP part
  per step), iterations per step (median, p95, max, per decade), solves per step, capped and
  failed solves, fallback and relaxed steps, the largest command difference.
- ``mj_step`` of the plant (the scenario's RK4 on the packaged scene.xml): the floor.
- closed-loop real-time factor (sim time / wall time) with the logs off and on (MCAP + Rerun),
  and with the logs on for each packaged scenario at full length (``rtf_logs_on_<name>``,
  with the median control step inside that loop; ``rtf_logs_on_circle_one_thread`` /
  ``_log_thread``: the circle again without and with the log worker's thread,
  :mod:`mjspace.sim.log_worker`); the control step inside the closed loop with each solver,
  and every step's ratio to mink's (``ratio_to_mink_daqp`` / ``_osqp``,
  ``closed_loop_ratio_to_mink_daqp`` / ``_osqp``); and both steps, ours and mink's, timed right
  after the plant's substeps of one control period, as the loop runs them (``*_after_plant_*``):
  the in-loop comparison with the same cache conditions on both sides.
- control step against the number of arms (1 to 4; Table 1's arm mounted N times around the
  base), with the exponent k of a fitted t ~ N^k.
- collision avoidance (:mod:`.collision`): circle_clearance's control step with and without the
  collision_avoidance piece on the same states, the piece's geometry alone, and every run's
  clearance figures for the logs (``collision_*``, ``clearance_figures_median_us``).
- a peer: one mink differential-IK step (two FrameTasks, a PostureTask, a 0.5 rad/s
  VelocityLimit, daqp through qpsolvers) on the same model, if mink is installed (:mod:`.peer`).
  Every whole step and mink's are timed taking turns in blocks of 10 calls
  (:mod:`.side_by_side`), warm and after the plant's substeps, and mink's step is timed just
  before and after each closed loop whose in-loop step is compared with it: on this shared VM
  a step's median drifts by up to 2x between runs minutes apart, and a ratio of two steps
  timed one after the other carried that drift.

- start-up (:mod:`.startup`): ``mjspace run circle`` for one control step in a new process, with
  the grasp kept on disk and solved (``startup_s``, ``startup_grasp_solved_s``).

``mjspace bench --throughput`` measures instead the sweep's runs per minute on 1 and 2
workers, process pool and Ray, side by side (:mod:`mjspace.sweep.throughput`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .after_plant import after_plant_rows
from .arms import arms_keys, arms_scaling
from .collision import collision_costs, collision_keys, collision_rows
from .machine import machine
from .peer import mink_step as make_mink_step
from .side_by_side import repeated, steps_side_by_side
from .solver_compare import BACKENDS, COUNTS, backend_rows, compare_backends, qp_parts
from .speed_keys import packaged_logs_on, packaged_rows, speed_keys
from .startup import startup_times
from .timing import ns, stats, time_sequence

__all__ = ["main", "run_bench"]


def _scenario(duration: float | None, name: str = "circle", **controller):
    """A packaged scenario, `duration` [s] long (None: its own length), with controller overrides."""
    from ..scenario.toml_io import load_scenario

    sc = load_scenario(name)
    if duration is not None:
        sc = dataclasses.replace(sc, trajectory=dataclasses.replace(sc.trajectory, duration=duration))
    if controller:
        sc = dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, **controller))
    return sc


def _closed_loop(duration: float, record_states: bool, **controller):
    """One closed-loop run with the logs off; returns (rtf, states seen by the controller, summary)."""
    from ..sim.factory import build_simulation

    sim = build_simulation(_scenario(duration, **controller))
    states: list[tuple] = []

    def record(inputs: tuple) -> None:  # one tuple append per step: negligible next to the step
        states.append(tuple(np.array(x, copy=True) for x in inputs))

    res = sim.run(on_step=record if record_states else None)
    status: list[str] = list(res.trace.rows.get("status", []))
    ct = res.trace.array("control_time")[:-1] * 1e9  # the last row has no command
    info = {
        "ended": res.ended,
        "sim_time_s": res.sim_time,
        "wall_s": res.wall_time,
        "steps_relaxed": int(sum(s == "relaxed" for s in status)),
        "steps_fallback": int(sum(s == "fallback" for s in status)),
        "solves_capped": int(res.trace.array("capped").sum()),
        "solves_failed": int(res.trace.array("failed").sum()),
        "steps": len(status),
        "solver": sim.task.settings.solver,
        "control_time": stats(ct),
    }
    return res.sim_time / res.wall_time, states, info


def _logs_on(duration: float):
    """The same closed loop through the runner with MCAP and Rerun on, and with both off.

    Returns (rtf with logs, rtf without, reason if unavailable). Both go through
    runner.execute so that only the recorders differ; rerun is imported first so its
    one-off import (about 0.5 s) is not billed to the run.
    """
    try:
        import rerun  # noqa: F401

        from ..recorders import McapRecorder, RerunRecorder  # noqa: F401
        from ..sim.runner import execute
    except Exception as exc:
        return None, None, f"recorders unavailable: {type(exc).__name__}: {exc}"
    with tempfile.TemporaryDirectory(prefix="mjspace-bench-") as tmp:
        try:
            on = execute(_scenario(duration), Path(tmp) / "on", mcap=True, rerun=True)
            off = execute(_scenario(duration), Path(tmp) / "off", mcap=False, rerun=False)
        except Exception as exc:
            return None, None, f"logged run failed: {type(exc).__name__}: {exc}"
        rtf = lambda o: o.result.sim_time / o.result.wall_time  # noqa: E731
        return rtf(on), rtf(off), None


def _steps(states, repeats, **controller):  # noqa: C901
    """Per-part timings of the control step over the recorded states, for one controller config,
    and the whole step as a callable ("full": state -> command, with its own warm-started
    solvers), which :func:`_side_by_side` times beside the others."""
    from ..control import make_controller
    from ..sim.factory import build_simulation

    sim = build_simulation(_scenario(1.0, **controller))
    task, ctrl = sim.task, make_controller(sim.task)
    ev = task.eval
    index = task.settings.index

    def full(s):
        ctrl(task.terms(*s, True))

    def model(s):
        task.terms(*s, False)

    out: dict = {"full": full, "model": stats(time_sequence(model, states, repeats))}

    grads = []
    for _ in range(repeats):
        for s in states:
            task.terms(*s, False)
            st, u = task.last_state, task.direction(np.asarray(s[5], float))
            t0 = ns()
            ev.rate_gradient(st, index, u)
            grads.append(ns() - t0)
    out["gradient"] = stats(grads)
    terms = [task.terms(*s, True) for s in states]
    ctrl2 = make_controller(task)  # a fresh warm start along the sequence
    out["qp"] = stats(time_sequence(ctrl2, terms, repeats))
    # a finer profile of the model part
    prof = {}
    prof["kinematics_momentum_J"] = stats(time_sequence(lambda s: ev.state(s[0], s[1], s[2]), states, repeats))
    sts = [ev.state(s[0], s[1], s[2]) for s in states]

    def manip(st):
        if task.fast is not None:  # the compiled state carries M and m^w already: what terms() adds
            task.fast.index_w_of(st)
            return
        st.M = None
        M = ev.manipulability(st)
        ev.index_w(M)

    prof["manipulability_M_mw_ms"] = stats(time_sequence(manip, sts, repeats))
    sigma = task.fast.sigma_min_sq_of if task.fast is not None else (lambda st: ev.sigma_min_sq(st.JJt))
    prof["sigma_min"] = stats(time_sequence(sigma, sts, repeats))
    prof.update(qp_parts(make_controller(task), terms, repeats))
    out["profile"] = prof
    return out


def _solvers(states, repeats):
    """The QP controller with OSQP and with DAQP on the same task terms (built once from the states)."""
    from ..sim.factory import build_simulation

    task = build_simulation(_scenario(1.0)).task
    return compare_backends(task, [task.terms(*st, True) for st in states], repeats)


def _reference(states, n_ref: int):
    from ..control import make_controller
    from ..sim.factory import build_simulation

    sim = build_simulation(_scenario(1.0, gradient="reference"))
    task, ctrl = sim.task, make_controller(sim.task)
    picks = states[:: max(1, len(states) // n_ref)][:n_ref]
    ctrl(task.terms(*picks[0], True))  # warm the solver
    t = []
    for s in picks:
        t0 = ns()
        ctrl(task.terms(*s, True))
        t.append(ns() - t0)
    return stats(t)


def _mj_step(n: int):
    import mujoco

    from ..sim.factory import build_simulation

    sim = build_simulation(_scenario(1.0))
    sim.reset()
    m = sim.plant.model
    d = mujoco.MjData(m)
    d.qpos[:] = sim.plant.data.qpos
    d.qvel[:] = sim.plant.data.qvel
    d.ctrl[:] = sim.plant.data.ctrl
    for _ in range(50):
        mujoco.mj_step(m, d)
    t = []
    for _ in range(n):
        t0 = ns()
        mujoco.mj_step(m, d)
        t.append(ns() - t0)
    integ = mujoco.mjtIntegrator(m.opt.integrator).name.replace("mjINT_", "")
    return {**stats(t), "integrator": integ, "timestep_s": float(m.opt.timestep), "substeps": sim.substeps}


def _steps_and_loops(solver: str, other: str, dur: float, repeats: int, block: int, say: Callable[[str], None]):
    """The closed loops with both solvers (logs off, `dur` [s] each; the first records the states)
    with `block` mink steps timed just before and after each, the step's parts with both solvers
    and on the numpy evaluator, and the whole steps with mink's taking turns (warm, and after the
    plant's substeps). Returns (rtf_off, states, loop_info, loop_other, default, alt, numpy_ev,
    mink figures or None, mink's reason or None); each step dict's "step" / "step_after_plant"
    are the side-by-side figures."""
    say("mink")
    mink_step, mink_info, mink_reason = make_mink_step()
    say(f"closed loops with {solver} and {other}, logs off ({dur} s of sim each), mink's step beside them")
    mink_around = [repeated(mink_step, block)]
    rtf_off, states, loop_info = _closed_loop(dur, record_states=True)
    mink_around.append(repeated(mink_step, block))
    _, _, loop_other = _closed_loop(dur, record_states=False, solver=other)
    mink_around.append(repeated(mink_step, block))
    say(f"control step's parts ({solver}, the default; {other}; {solver} on the numpy evaluator)")
    default = _steps(states, repeats)
    alt = _steps(states, repeats, solver=other)
    numpy_ev = _steps(states, 1, evaluator="numpy")
    say("whole steps side by side: both solvers, the numpy evaluator, mink")
    side = steps_side_by_side(
        {solver: default["full"], other: alt["full"], "numpy": numpy_ev["full"]}, states, repeats, mink_step
    )
    for name, d in ((solver, default), (other, alt), ("numpy", numpy_ev)):
        d["step"], d["step_after_plant"] = side[name]["warm"], side[name]["after_plant"]
    mk = None
    if mink_step is not None:  # its warm step (taking turns with ours), after the plant, beside each loop
        beside = {solver: mink_around[0] + mink_around[1], other: mink_around[1] + mink_around[2]}
        mk = {
            **side["mink"]["warm"],
            **(mink_info or {}),
            "after_plant": side["mink"]["after_plant"],
            "beside_loop": {k: stats(v)["median_us"] for k, v in beside.items()},
        }
    return rtf_off, states, loop_info, loop_other, default, alt, numpy_ev, mk, mink_reason


def run_bench(repeats: int | None = None, quick: bool = False, progress: Callable[[str], None] | None = None) -> dict:
    """Every measurement, as one flat-ish dict (see the module docstring)."""
    from ..scenario.toml_io import load_scenario

    say = progress or (lambda msg: None)
    ran_on = machine()  # (its load average before the bench's own load)
    repeats = repeats or (2 if quick else 5)
    dur = 1.0 if quick else 2.0
    s0 = load_scenario("circle").controller
    other = "osqp" if s0.solver == "daqp" else "daqp"
    rtf_off, states, loop_info, loop_other, default, alt, numpy_ev, mk, mink_reason = _steps_and_loops(
        s0.solver, other, dur, repeats, 200 if quick else 500, say
    )
    say("reference step")
    ref = _reference(states, 3 if quick else 10)
    say("osqp vs daqp")
    solvers = _solvers(states, 1 if quick else 2)
    say("mj_step")
    mj = _mj_step(2000 if quick else 10000)
    say(f"closed loop through the runner, logs on and off ({10.0 if not quick else dur} s of sim each)")
    rtf_on, rtf_runner_off, logs_reason = _logs_on(10.0 if not quick else dur)
    say(f"collision avoidance: circle_clearance's step with and without the piece ({dur} s of states)")
    collision = collision_costs(dur, repeats)
    say("packaged scenarios, full length, logs on")
    packaged = {} if quick else packaged_logs_on()
    say("start-up: mjspace run circle for one step, the grasp kept and solved")
    startup = startup_times(1 if quick else 3)
    step_med = default["step"]["median_us"]
    by = {s0.solver: default, other: alt}
    in_loop = {s0.solver: loop_info["control_time"]["median_us"], other: loop_other["control_time"]["median_us"]}
    return {
        "solver": s0.solver,
        "gradient": s0.gradient,
        "index": s0.index,
        "states": len(states),
        "repeats": repeats,
        "control_step_median_us": step_med,
        "control_step_p95_us": default["step"]["p95_us"],
        "model_median_us": default["model"]["median_us"],
        "gradient_median_us": default["gradient"]["median_us"],
        "qp_median_us": default["qp"]["median_us"],
        "reference_step_median_us": ref["median_us"],
        "speedup": ref["median_us"] / step_med,
        "speedup_model_gradient": (ref["median_us"] - default["qp"]["median_us"])
        / (default["model"]["median_us"] + default["gradient"]["median_us"]),
        "closed_loop_control_step_median_us": loop_info["control_time"]["median_us"],
        "closed_loop_control_step_p95_us": loop_info["control_time"]["p95_us"],
        "control_step_daqp_median_us": by["daqp"]["step"]["median_us"],
        "control_step_daqp_p95_us": by["daqp"]["step"]["p95_us"],
        "control_step_osqp_median_us": by["osqp"]["step"]["median_us"],
        "control_step_osqp_p95_us": by["osqp"]["step"]["p95_us"],
        **{f"{b}_solve_{q}_us": solvers[b][f"{q}_us"] for b in BACKENDS for q in ("median", "p95")},
        **{f"{b}_{k}": solvers[b][k] for b in BACKENDS for k in COUNTS},
        "osqp_daqp_max_abs_diff": solvers["agreement_max_abs_rad_s"],
        "osqp_daqp_median_abs_diff": solvers["agreement_median_abs_rad_s"],
        "osqp_daqp_status_disagreements": solvers["status_disagreements"],
        "mj_step_median_us": mj["median_us"],
        "mj_step_integrator": mj["integrator"],
        "plant_substeps_per_control_step": mj["substeps"],
        "plant_per_control_step_us": mj["median_us"] * mj["substeps"],
        "rtf_loop_only": rtf_off,
        "rtf_logs_off": rtf_runner_off,
        "rtf_logs_on": rtf_on,
        "logging_cost_ratio": (rtf_runner_off / rtf_on) if rtf_on and rtf_runner_off else None,
        "logs_on_reason": logs_reason,
        "mink_step_median_us": mk["median_us"] if mk else None,
        "ratio_to_mink": (step_med / mk["median_us"]) if mk else None,
        **speed_keys(by, in_loop, mk, packaged, (default, numpy_ev)),
        "mink_reason": mink_reason,
        **arms_keys(arms_scaling(repeats, 20 if quick else 50, progress=say)),
        **collision_keys(collision),
        "closed_loop": {k: v for k, v in loop_info.items() if k != "control_time"},
        "profile_us": _profile(default),
        f"profile_us_{other}": _profile(alt),
        **startup,
        "machine": ran_on,
    }


def _profile(d: dict) -> dict:
    """Where the step goes (medians, us): the parts timed alone, and the remainders by difference."""
    p = {k: v["median_us"] for k, v in d["profile"].items()}
    model = d["model"]["median_us"]
    return {
        "kinematics_momentum_J": p["kinematics_momentum_J"],
        "manipulability_M_mw_ms": p["manipulability_M_mw_ms"],
        "sigma_min": p["sigma_min"],
        "terms_rest_pose_error_G_rhs_H": model
        - p["kinematics_momentum_J"]
        - p["manipulability_M_mw_ms"]
        - p["sigma_min"],
        "gradient_exact": d["gradient"]["median_us"],
        "qp_build": p["qp_build"],
        "qp_solve": p["qp_solve"],
        "command_split_clip_miss": p["command_split_clip_miss"],
    }


def _figure(x, unit=" us"):
    """A figure of the table: n/a, a float with its unit, or anything else right-aligned."""
    return "n/a" if x is None else (f"{x:10.1f}{unit}" if isinstance(x, float) else f"{x!s:>10}")


def _table(r: dict) -> str:
    f = _figure
    rows = [
        (
            f"control step ({r['solver']}, {r['index']}, {r['gradient']} gradient)",
            f(r["control_step_median_us"]),
            f(r["control_step_p95_us"]),
        ),
        ("  model (FK, J, momentum, G, e, M)", f(r["model_median_us"]), ""),
        ("  gradient (exact)", f(r["gradient_median_us"]), ""),
        ("  QP (problems, solves, command)", f(r["qp_median_us"]), ""),
        (
            "control step, in the closed loop (trace)",
            f(r["closed_loop_control_step_median_us"]),
            f(r["closed_loop_control_step_p95_us"]),
        ),
        ("control step, daqp", f(r["control_step_daqp_median_us"]), f(r["control_step_daqp_p95_us"])),
        ("control step, osqp", f(r["control_step_osqp_median_us"]), f(r["control_step_osqp_p95_us"])),
        ("control step, numpy evaluator", f(r["control_step_numpy_evaluator_median_us"]), ""),
        (
            "  model / gradient, numpy evaluator",
            f(r["model_numpy_evaluator_median_us"]),
            f(r["gradient_numpy_evaluator_median_us"]),
        ),
        ("reference step (42 evaluations)", f(r["reference_step_median_us"]), ""),
        ("speedup (reference / fast, same solver)", f(r["speedup"], "x"), ""),
        ("speedup of model + gradient alone", f(r["speedup_model_gradient"], "x"), ""),
        *(row for b in BACKENDS for row in backend_rows(r, b, f)),
        (
            "  |thetadot_osqp - thetadot_daqp| max [rad/s]; steps with another verdict",
            f"{r['osqp_daqp_max_abs_diff']:13.2e}",
            f"{r['osqp_daqp_status_disagreements']}",
        ),
        (f"mj_step ({r['mj_step_integrator']})", f(r["mj_step_median_us"]), ""),
        (
            f"  plant per control step ({r['plant_substeps_per_control_step']} mj_step)",
            f(r["plant_per_control_step_us"]),
            "",
        ),
        ("closed-loop RTF, logs off", f(r["rtf_logs_off"], "x"), ""),
        ("closed-loop RTF, logs on", f(r["rtf_logs_on"], "x"), r["logs_on_reason"] or ""),
        ("logging cost (rtf off / on)", f(r["logging_cost_ratio"], "x"), ""),
        ("mink step", f(r["mink_step_median_us"]), r["mink_reason"] or ""),
        ("our step / mink step", f(r["ratio_to_mink"], "x"), ""),
        ("  daqp / osqp, bench", f(r["ratio_to_mink_daqp"], "x"), f(r["ratio_to_mink_osqp"], "x")),
        (
            "  daqp / osqp, in the closed loop",
            f(r["closed_loop_ratio_to_mink_daqp"], "x"),
            f(r["closed_loop_ratio_to_mink_osqp"], "x"),
        ),
        *after_plant_rows(r, f),
        *collision_rows(r, f),
        *packaged_rows(r, f),
        (
            "start-up, mjspace run circle for 1 step [s]: grasp kept / solved",
            f"{r['startup_s']:13.2f}",
            f"{r['startup_grasp_solved_s']:.2f} ({r['startup_grasp_kept_ratio']:.2f}x)",
        ),
    ]
    w = max(len(a) for a, _, _ in rows)
    lines = [f"{'':{w}}  {'median':>13}  {'p95':>13}"]
    lines += [f"{a:{w}}  {b:>13}  {c}" for a, b, c in rows]
    lines.append(
        "control step against the number of arms N (median us): "
        + ", ".join(f"N={k} {v:.0f}" for k, v in r["arms_control_step_median_us"].items())
        + f"; fitted t ~ N^{r['arms_exponent']:.2f}"
    )
    for key in [k for k in r if k.startswith("profile_us")]:
        which = r["solver"] if key == "profile_us" else key.removeprefix("profile_us_")
        lines.append(f"profile, {which} (median us): " + ", ".join(f"{k} {v:.1f}" for k, v in r[key].items()))
    cl = r["closed_loop"]
    lines.append(
        f"closed loop ({cl['solver']}): {cl['steps']} steps, {cl['steps_relaxed']} relaxed, "
        f"{cl['steps_fallback']} fallback, {cl['solves_capped']} capped and {cl['solves_failed']} failed solves, "
        f"ended {cl['ended']}"
    )
    m = r["machine"]
    load = "n/a" if m["load_average_1min"] is None else f"{m['load_average_1min']:.2f}"
    lines.append(f"machine: {m['cpu']}, {m['cores']} cores, {m['simd']}, load average {load} at the start")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="mjspace bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--repeats", type=int, default=None, help="passes over the recorded states (default 5, quick 2)")
    p.add_argument("--quick", action="store_true", help="1 s of closed loop and fewer samples")
    p.add_argument(
        "--throughput",
        action="store_true",
        help="instead: sweep runs per minute on 1 and 2 workers, pool and Ray, side by side",
    )
    p.add_argument("--runs", type=int, default=4, help="with --throughput: runs per configuration (default 4)")
    p.add_argument("--duration", type=float, default=2.0, help="with --throughput: each run's length [s] (default 2)")
    args = p.parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        p.error("--repeats must be >= 1")
    say = None if args.json else (lambda msg: print(f"... {msg}", file=sys.stderr, flush=True))
    if args.throughput:
        from ..sweep.throughput import format_throughput, measure_throughput

        if args.runs < 1 or not args.duration > 0:
            p.error("--runs must be >= 1 and --duration > 0")
        t = measure_throughput(points=args.runs, duration=args.duration, say=say)
        print(json.dumps(t) if args.json else format_throughput(t))
        return 0
    r = run_bench(args.repeats, args.quick, say)
    print(json.dumps(r, indent=None if args.json else 2) if args.json else _table(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
