"""The paper's experiments as a list of runs, and the code that runs them (report.py writes the report).

Everything here produces data; nothing here draws or judges. A reproduction is

- the Fig. 3 sweep (analytical model only, :func:`stretch_sweep`): m^w and m^s as the
  target moves along +x from 1.5 m to the reach limit;
- a list of closed-loop runs (:func:`plan`), each a :class:`RunSpec`: a packaged scenario,
  dotted-key overrides, a "reading" of what the paper leaves open, and the starting grasp;
- :func:`run_all`, which spreads the runs and the sweep over processes. Each run writes
  its own folder (summary.json, timeseries.npz, scenario.toml, and report_extra.json with
  the quantities the report needs that the summary does not carry).

A run that faults, tears its welds or raises still yields a record: the report says what
failed instead of silently leaving it out.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "RunSpec",
    "Reading",
    "READINGS",
    "PAPER_ALPHAS",
    "QUICK_ALPHAS",
    "plan",
    "run_spec",
    "run_all",
    "stretch_sweep",
    "controller_base_twist",
    "load_trace",
]

# --------------------------------------------------------------------------------------
# what to run
# --------------------------------------------------------------------------------------

PAPER_ALPHAS = (0.0, 10.0, 20.0, 35.0, 50.0)  # Fig. 5 sweep on the circle (35: the paper's choice)
QUICK_ALPHAS = (0.0, 35.0, 50.0)
FULL_DURATIONS = {"self_motion": 10.0, "circle": 10.0, "sine": 12.0}  # one period each (READING.md)
QUICK_DURATIONS = {"self_motion": 2.0, "circle": 2.0, "sine": 2.0}


@dataclass(frozen=True)
class Reading:
    """One way of filling a gap the paper leaves open (see README "ablation")."""

    name: str
    label: str
    overrides: tuple = ()  # ((dotted key, value), ...)
    grasp: str = "min-norm"  # "min-norm" | "second": the starting joint vector


READINGS = (
    Reading("baseline", "as packaged: target in the model, full pose, inertial frame, min-norm grasp"),
    Reading(
        "no-target", "controller's momentum model leaves the 100 kg target out", (("model.include_target", False),)
    ),
    Reading("position-only", "only the target position is tracked (attitude free)", (("trajectory.pose", "position"),)),
    Reading("base-frame", "the reference is given relative to the base", (("trajectory.frame", "base"),)),
    Reading("second-grasp", "start from each arm's second-smallest local minimum of |theta|", (), "second"),
)


@dataclass(frozen=True)
class RunSpec:
    key: str  # unique, also the run's folder name under <out>/runs/
    scenario: str  # packaged scenario name
    overrides: tuple = ()  # ((dotted key, value), ...)
    reading: str = "baseline"
    grasp: str = "min-norm"
    group: str = ""  # "main" | "alpha" | "ablation"

    def override_dict(self) -> dict:
        return dict(self.overrides)


def plan(
    quick: bool = False, durations: dict | None = None, alphas=None, readings=READINGS, duration_scale: float = 1.0
) -> list[RunSpec]:
    """The runs of a reproduction, in a stable order.

    Main (baseline reading): self_motion/qp; circle and sine with pi, gp, qp. Fig. 5:
    circle/qp for every alpha (35 is the main circle run). Ablation: for every other
    reading, self_motion/qp and circle, sine with pi and qp (the claims a reading can move).
    `durations` maps scenario name -> seconds (default: one period each, or 2 s with `quick`),
    scaled by `duration_scale`.
    """
    dur = dict(QUICK_DURATIONS if quick else FULL_DURATIONS)
    dur.update(durations or {})
    dur = {k: round(v * duration_scale, 6) for k, v in dur.items()}
    alphas = tuple(QUICK_ALPHAS if quick else PAPER_ALPHAS) if alphas is None else tuple(alphas)
    specs: list[RunSpec] = []

    def add(reading: Reading, scenario: str, method: str, group: str, extra=()):
        over = (("trajectory.duration", dur[scenario]), ("controller.method", method), *reading.overrides, *extra)
        suffix = "".join(f"-{k.split('.')[-1]}={v:g}" for k, v in extra)
        key = f"{reading.name}-{scenario}-{method}{suffix}"
        specs.append(RunSpec(key, scenario, over, reading.name, reading.grasp, group))

    base = readings[0]
    add(base, "self_motion", "qp", "main")
    for sc in ("circle", "sine"):
        for m in ("pi", "gp", "qp"):
            add(base, sc, m, "main")
    for a in alphas:
        if a != 35.0:  # the packaged circle alpha: that run is the main circle/qp run
            add(base, "circle", "qp", "alpha", (("controller.alpha", float(a)),))
    for r in readings[1:]:
        add(r, "self_motion", "qp", "ablation")
        for sc in ("circle", "sine"):
            for m in ("pi", "qp"):
                add(r, sc, m, "ablation")
    return specs


# --------------------------------------------------------------------------------------
# starting grasps
# --------------------------------------------------------------------------------------

# --------------------------------------------------------------------------------------
# one run (in a worker process)
# --------------------------------------------------------------------------------------


def controller_base_twist(sim, rows: dict) -> np.ndarray:
    """The base twist (K, 6) that the CONTROLLER's momentum model predicts from the recorded
    joint rates, -H_bc^-1 H_mc thetadot at each recorded (base pose, theta), zero momentum.

    The summary's "predicted base twist" check uses the plant's judge, which always has
    the target; this is the controller's own model (without the target when
    model.include_target = false), so comparing it with the recorded base twist shows
    what that model gets wrong.
    """
    from ..model.lie import quat_to_mat
    from ..model.momentum import base_twist_from_joint_rates

    theta = np.asarray(rows["theta"], float)
    if len(theta) == 0:
        return np.zeros((0, 6))
    kin = sim.chain.fk(np.asarray(rows["base_pos"], float), quat_to_mat(np.asarray(rows["base_quat"], float)), theta)
    mm = sim.task.momentum.matrices(kin)
    return base_twist_from_joint_rates(mm, np.asarray(rows["thetadot"], float))


def _rel_err(actual: np.ndarray, pred: np.ndarray) -> float | None:
    if len(actual) == 0:
        return None
    peak = float(np.max(np.linalg.norm(actual, axis=1)))
    if peak <= 0 or not np.isfinite(peak):
        return None
    return float(np.max(np.linalg.norm(actual - pred, axis=1)) / peak)


def _trend(t: np.ndarray, m: np.ndarray) -> float | None:
    """Slope of m/m0 over the last 20 % of the run [1/s] (is the index still rising?)."""
    if len(t) < 10 or not m[0]:
        return None
    k = max(int(0.8 * len(t)), 0)
    tt, mm = t[k:], m[k:] / m[0]
    if len(tt) < 2 or tt[-1] <= tt[0]:
        return None
    return float(np.polyfit(tt, mm, 1)[0])


def run_spec(spec: RunSpec, root: str | Path, model_path: str | Path | None = None) -> dict:
    """Run one spec into root/<key>/ and return its record (never raises).

    Record: key, spec (dict), out_dir, summary (the run's summary.json content, or a
    stand-in with ended = "error" when the run could not start), extra (report_extra.json:
    controller-model base-twist error, the index's trend at the end, relaxed fractions),
    wall_s (the process's wall time for the whole run, setup included), error (traceback or None).
    `model_path`: the MJCF scene (default: the package's mjcf/scene.xml).
    """
    from ..model.ik import grasp_configuration
    from ..scenario.toml_io import load_scenario, scenario_to_dict, with_overrides
    from ..sim.runner import execute

    t0 = time.perf_counter()
    out_dir = Path(root) / spec.key
    rec = {
        "key": spec.key,
        "spec": asdict(spec),
        "out_dir": str(out_dir),
        "summary": None,
        "extra": {},
        "wall_s": None,
        "error": None,
    }
    sc = None
    try:
        over = spec.override_dict()
        # The starting grasp: each arm's second local minimum of the norm (model.grasp_branch = 1).
        if spec.grasp == "second":
            over["model.grasp_branch"] = 1
        sc = with_overrides(load_scenario(spec.scenario), **over)
        grasp_note = {"source": "min-norm" if spec.grasp != "second" else "model.grasp_branch = 1"}

        def setup(sim):
            grasp_note["min_norm"] = float(
                np.linalg.norm(
                    sim.theta0
                    if spec.grasp != "second"
                    else grasp_configuration(sim.chain, sim.reference.position(0.0), sim.reference.quat_at(0.0))[0]
                )
            )

        from ..sim.plant import DEFAULT_MODEL

        outcome = execute(
            sc, out_dir, mcap=False, rerun=False, progress=False, setup=setup, model_path=model_path or DEFAULT_MODEL
        )
        rec["summary"] = outcome.summary
        rows = outcome.result.trace.rows
        extra = _extra(outcome.sim, rows, outcome.summary)
        extra.update({f"grasp_{k}": v for k, v in grasp_note.items()})
        np.savez_compressed(
            out_dir / "report_extra.npz",
            base_twist_ctrl=extra.pop("_pred"),
            feas_time=extra.pop("_feas_t"),
            feas_rate=extra.pop("_feas_rate"),
        )
        rec["extra"] = extra
    except BaseException as exc:  # noqa: BLE001 - a failed run is reported, not raised
        if isinstance(exc, KeyboardInterrupt):
            rec["error"] = "interrupted"
        else:
            rec["error"] = traceback.format_exc()
        summ = out_dir / "summary.json"
        if summ.exists():
            rec["summary"] = json.loads(summ.read_text())
        else:
            rec["summary"] = {
                "scenario": spec.scenario,
                "controller": dict(spec.overrides).get("controller.method"),
                "ended": "error",
                "valid": False,
                "invalid_reason": f"{type(exc).__name__}: {exc}",
                "parameters": scenario_to_dict(sc) if sc is not None else None,
            }
    rec["wall_s"] = time.perf_counter() - t0
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "report_extra.json").write_text(
        json.dumps({k: v for k, v in rec.items() if k != "summary"}, indent=2, default=str) + "\n"
    )
    return rec


def min_max_rate(sim, rows: dict, every: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Smallest max |thetadot_i| that meets the task equality J thetadot = G^T xdot_t^d + Lambda e
    at every `every`-th recorded state (the QP's Eq. 22b without its slack), by a linear program.

    Above the rate limit the paper's QP has no solution at that state: any controller that
    keeps the limit must miss the task there. Returns (time (K,), rate (K,) [rad/s]; NaN where
    the LP failed).
    """
    from scipy.optimize import linprog

    from ..control.task import TaskModel
    from ..model.lie import quat_to_mat

    t_all = np.asarray(rows.get("time", []), float)
    idx = np.arange(0, len(t_all), max(int(every), 1))
    n = sim.chain.n
    out = np.full(len(idx), np.nan)
    c = np.zeros(n + 1)
    c[-1] = 1.0
    A_ub = np.vstack([np.hstack([np.eye(n), -np.ones((n, 1))]), np.hstack([-np.eye(n), -np.ones((n, 1))])])
    b_ub = np.zeros(2 * n)
    bounds = [(None, None)] * n + [(0, None)]
    for j, k in enumerate(idx):
        pos, R, twist = sim._reference_at(k * sim.scenario.controller.control_period)
        terms = sim.task.terms(
            np.asarray(rows["base_pos"][k], float),
            quat_to_mat(np.asarray(rows["base_quat"][k])),
            np.asarray(rows["theta"][k], float),
            pos,
            R,
            twist,
            need_gradient=False,
        )
        J, rhs = terms.J, terms.rhs
        if terms.free_rotation:
            P = TaskModel.free_rotation_projector(terms)
            J, rhs = P @ J, P @ rhs
        res = linprog(
            c,
            A_ub=A_ub,
            b_ub=b_ub,
            A_eq=np.hstack([J, np.zeros((J.shape[0], 1))]),
            b_eq=rhs,
            bounds=bounds,
            method="highs",
        )
        if res.status == 0:
            out[j] = res.x[-1]
    return t_all[idx], out


def _extra(sim, rows: dict, summary: dict) -> dict:
    a = lambda k: np.asarray(rows.get(k, []), dtype=float)  # noqa: E731
    bt = a("base_twist").reshape(-1, 6)
    pred_ctrl = controller_base_twist(sim, rows)
    pred_judge = a("base_twist_pred").reshape(-1, 6)
    active = np.asarray(rows.get("active", []), dtype=bool)
    relaxed = np.asarray(rows.get("relaxed", []), dtype=bool)
    cmd = a("command").reshape(-1, sim.chain.n)
    limit = float(sim.scenario.controller.rate_limit)
    n_act = int(active.sum())
    over = (np.abs(cmd[active]) > limit * (1 + 1e-9)).any(axis=1) if n_act else np.zeros(0, bool)
    t = a("time")
    key = "mw" if sim.scenario.controller.index == "mw" else "ms"
    m = a(key)
    try:
        ft, fr = min_max_rate(sim, rows)
    except Exception:  # noqa: BLE001 - a diagnostic, not the run
        ft, fr = np.zeros(0), np.zeros(0)
    good = np.isfinite(fr)
    status = summary.get("solver", {}).get("status_counts", {}) if summary else {}
    return {
        "_pred": pred_ctrl,
        "_feas_t": ft,
        "_feas_rate": fr,
        "min_max_rate_initial": float(fr[0]) if len(fr) and good[0] else None,
        "min_max_rate_max": float(fr[good].max()) if good.any() else None,
        "infeasible_fraction": float((fr[good] > limit * (1 + 1e-6)).mean()) if good.any() else None,
        "fallback_steps": int(status.get("fallback", 0)),
        "source_hash": SOURCE_HASH,
        "controller_model_includes_target": bool(sim.task.momentum.include_target),
        "base_twist_err_controller_model": _rel_err(bt, pred_ctrl),
        "base_twist_err_judge": _rel_err(bt, pred_judge),
        "relaxed_fraction": float(relaxed[active].mean()) if n_act else None,
        "over_limit_fraction": float(over.mean()) if n_act else None,
        "index_trend_end_per_s": _trend(t, m),
        "theta0_norm": float(np.linalg.norm(sim.theta0)),
    }


def load_trace(out_dir: str | Path) -> dict | None:
    """timeseries.npz (+ report_extra.npz) of a run folder as a dict, or None if there is none."""
    out_dir = Path(out_dir)
    ts = out_dir / "timeseries.npz"
    if not ts.exists():
        return None
    with np.load(ts) as d:
        rows = {k: d[k] for k in d.files}
    ex = out_dir / "report_extra.npz"
    if ex.exists():
        with np.load(ex) as d:
            rows.update({k: d[k] for k in d.files})
    return rows


# --------------------------------------------------------------------------------------
# Fig. 3: the stretch sweep (analytical model)
# --------------------------------------------------------------------------------------


def _reach_limit(chain, x_lo: float, x_hi: float, tol: float, log: list) -> tuple[float, float]:
    """Bisect on grasp_configuration's UnreachableError: (last reachable x, first unreachable x)."""
    from ..errors import UnreachableError
    from ..model.ik import grasp_configuration

    while x_hi - x_lo > tol:
        x = 0.5 * (x_lo + x_hi)
        try:
            grasp_configuration(chain, [x, 0.0, 0.0])
            x_lo = x
        except UnreachableError as exc:
            log.append({"x": x, "error": str(exc)})
            x_hi = x
    return x_lo, x_hi


def _continuation(
    chain,
    manip,
    theta0: np.ndarray,
    x0: float,
    x_max: float,
    dx: float,
    u: np.ndarray,
    min_dx: float = 1e-5,
    record_every: float = 0.01,
):
    """Follow one branch of grasps from theta0 at x0 along +x with min-norm Newton steps,
    halving the step where Newton fails, until the step falls below min_dx (the reach limit
    of this branch). Returns x, theta, mw, ms, sigma_min arrays (recorded every `record_every`
    m, and densely over the last stretch)."""
    from ..model.grasp import desired_ee_poses

    I3 = np.eye(3)[None]
    z3 = np.zeros((1, 3))

    def newton(theta, x):
        p_des, R_des = desired_ee_poses(np.array([x, 0.0, 0.0]), np.eye(3), chain.grasp)
        for _ in range(30):
            kin = chain.fk(z3, I3, theta[None])
            _, Jm = chain.jacobians(kin)
            e = np.concatenate(
                [
                    np.concatenate([p_des[i] - kin.ee_p[0, i], _rot_err(R_des[i], kin.ee_R[0, i])])
                    for i in range(chain.n_arms)
                ]
            )
            if np.abs(e).max() < 1e-11:
                return theta, True
            step = np.linalg.lstsq(Jm[0], e, rcond=None)[0]
            if np.abs(step).max() > 0.2:
                return theta, False
            theta = theta + step
        return theta, False

    xs, ths = [x0], [theta0.copy()]
    theta, x, h = theta0.copy(), x0, dx
    while x < x_max and h >= min_dx:
        new, ok = newton(theta, x + h)
        if ok:
            x, theta = x + h, new
            xs.append(x)
            ths.append(theta.copy())
            h = min(dx, 1.5 * h)
        else:
            h *= 0.5
    xs, ths = np.array(xs), np.array(ths)
    B = len(xs)
    M = manip.matrix(np.zeros((B, 3)), np.broadcast_to(np.eye(3), (B, 3, 3)), ths)
    from ..model.manipulability import index_s, index_w

    kin = chain.fk(np.zeros((B, 3)), np.broadcast_to(np.eye(3), (B, 3, 3)), ths)
    _, Jm = chain.jacobians(kin)
    smin = np.linalg.svd(Jm, compute_uv=False)[:, -1]
    return xs, ths, index_w(M), index_s(M, u), smin, x + h


def _rot_err(R_des, R):
    from ..model.lie import rotation_error

    return rotation_error(R_des, R)


def stretch_sweep(quick: bool = False, x_start: float = 1.5) -> dict:
    """Fig. 3: m^w and m^s (u = +x, the stretching direction) with the target moved along +x.

    Two ways of choosing the joint vector for each x:
    - "min-norm": ik.grasp_configuration at each x (the paper's initial-configuration rule
      applied per point; it may jump between branches);
    - "continuation": start from the min-norm grasp at x_start and follow that branch with
      min-norm Newton steps (a continuous stretch, which is what "the arms stretching" means).
    The reach limit is bisected on grasp_configuration's UnreachableError. Base at the
    origin, target attitude identity, rate limit 0.5 rad/s (W), target in the momentum model.
    """
    from ..errors import UnreachableError
    from ..model.ik import grasp_configuration
    from ..model.kinematics import ChainModel
    from ..model.manipulability import ManipulabilityModel
    from ..model.momentum import MomentumModel
    from ..robot.description import paper_robot

    t0 = time.perf_counter()
    chain = ChainModel(paper_robot())
    manip = ManipulabilityModel(chain, MomentumModel(chain, include_target=True), np.full(chain.n, 0.5))
    u = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    coarse = 0.5 if quick else 0.1  # [m] min-norm grasps every `coarse` along x
    log: list = []
    xs, ths = [], []
    x = x_start
    x_fail = None
    while x < 8.0:
        try:
            th, _ = grasp_configuration(chain, [x, 0.0, 0.0])
        except UnreachableError as exc:
            log.append({"x": x, "error": str(exc)})
            x_fail = x
            break
        xs.append(x)
        ths.append(th)
        x = round(x + coarse, 10)
    if x_fail is None or not xs:
        raise RuntimeError(f"no reach limit found along +x up to {x} m (sweep log: {log[-1:] or 'empty'})")
    x_lo, x_hi = _reach_limit(chain, xs[-1], x_fail, 0.05 if quick else 0.002, log)
    if x_lo > xs[-1]:
        xs.append(x_lo)
        ths.append(grasp_configuration(chain, [x_lo, 0.0, 0.0])[0])
    X, TH = np.array(xs), np.array(ths)
    B = len(X)
    eye = np.broadcast_to(np.eye(3), (B, 3, 3))
    M = manip.matrix(np.zeros((B, 3)), eye, TH)
    from ..model.manipulability import index_s, index_w

    mw_min, ms_min = index_w(M), index_s(M, u)
    cx, cth, cmw, cms, csmin, c_fail = _continuation(
        chain, manip, TH[0], float(X[0]), x_hi + 0.5, 0.02 if quick else 0.005, u
    )
    # Ellipses for Fig. 3(a): the target-linear-velocity ellipsoid's x-y section at a few stretches.
    pick = np.unique(np.clip(np.searchsorted(cx, np.linspace(cx[0], cx[-1], 4)), 0, len(cx) - 1))
    kin = chain.fk(np.zeros((len(pick), 3)), np.broadcast_to(np.eye(3), (len(pick), 3, 3)), cth[pick])
    Mp = manip.matrix(np.zeros((len(pick), 3)), np.broadcast_to(np.eye(3), (len(pick), 3, 3)), cth[pick])
    shapes = []
    for j, i in enumerate(pick):
        pts = np.vstack([np.zeros(3), kin.joint_p[j, :7]])
        pts2 = np.vstack([np.zeros(3), kin.joint_p[j, 7:]])
        shapes.append(
            {
                "x": float(cx[i]),
                "arm0": pts.tolist(),
                "arm1": pts2.tolist(),
                "target": kin.target_p[j].tolist(),
                "Mxy": Mp[j, :2, :2].tolist(),
            }
        )
    return {
        "u": u.tolist(),
        "rate_limit": 0.5,
        "x_start": x_start,
        "reach_limit": {"last_reachable": x_lo, "first_unreachable": x_hi, "method": "bisection on UnreachableError"},
        "min_norm": {
            "x": X.tolist(),
            "mw": mw_min.tolist(),
            "ms": ms_min.tolist(),
            "theta_norm": np.linalg.norm(TH, axis=1).tolist(),
        },
        "continuation": {
            "x": cx.tolist(),
            "mw": cmw.tolist(),
            "ms": cms.tolist(),
            "sigma_min_Jm": csmin.tolist(),
            "last_x": float(cx[-1]),
            "failed_at": float(c_fail),
        },
        "shapes": shapes,
        "unreachable_log": log[-3:],
        "wall_s": time.perf_counter() - t0,
    }


# --------------------------------------------------------------------------------------
# everything, in parallel
# --------------------------------------------------------------------------------------

_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def source_hash() -> str:
    """sha256 (12 hex) of the mjspace sources and the MJCF files as they are on disk now."""
    import hashlib

    pkg = Path(__file__).resolve().parents[1]  # mjspace/
    files = sorted(pkg.rglob("*.py")) + sorted(pkg.rglob("*.toml")) + sorted((pkg.parent / "mjcf").glob("*.xml"))
    h = hashlib.sha256()
    for f in files:
        try:
            h.update(str(f.relative_to(pkg.parent)).encode() + b"\0" + f.read_bytes())
        except OSError:
            pass
    return h.hexdigest()[:12]


SOURCE_HASH = source_hash()  # of the code this process imported (workers: at start-up)


def _worker_init() -> None:
    """Import the whole pipeline at worker start, so that every run of one reproduction uses the
    code as it was when the pool started (not whatever is on disk when its first task arrives)."""
    from .. import control  # noqa: F401
    from ..sim import loop, runner, summary, validation  # noqa: F401


def _sweep_job(quick: bool) -> dict:
    try:
        return {"ok": True, "data": stretch_sweep(quick)}
    except BaseException:  # noqa: BLE001
        return {"ok": False, "error": traceback.format_exc()}


def run_all(
    specs: list[RunSpec],
    root: str | Path,
    jobs: int = 2,
    quick: bool = False,
    sweep: bool = True,
    log=None,
    model_path: str | Path | None = None,
) -> tuple[dict, dict | None, bool]:
    """Run the Fig. 3 sweep and every spec over `jobs` processes (1: in this process).

    Returns ({key: record}, sweep result {"ok", "data"|"error"} or None, interrupted). Each
    worker builds its own Simulation; BLAS is held to one thread per worker so that `jobs`
    processes use `jobs` cores. On Ctrl-C the pending runs are cancelled and recorded as
    not run; what finished is kept, and interrupted is True.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    log = log or (lambda msg: None)
    records: dict = {}
    sweep_res = None
    interrupted = False
    if jobs <= 1:
        try:
            if sweep:
                sweep_res = _sweep_job(quick)
                log("fig3 sweep " + ("done" if sweep_res.get("ok") else "FAILED"))
            for s in specs:
                records[s.key] = run_spec(s, root, model_path)
                log(_line(records[s.key]))
                if records[s.key].get("error") == "interrupted" or _get_ended(records[s.key]) == "interrupted":
                    raise KeyboardInterrupt
        except KeyboardInterrupt:
            interrupted = True
            for s in specs:
                records.setdefault(s.key, _dead(s, root, "not run: interrupted"))
        return records, sweep_res, interrupted
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    for k in _THREAD_VARS:
        os.environ.setdefault(k, "1")
    import multiprocessing as mp

    try:
        with ProcessPoolExecutor(
            max_workers=jobs, mp_context=mp.get_context("spawn"), initializer=_worker_init
        ) as pool:
            futs = {}
            if sweep:
                futs[pool.submit(_sweep_job, quick)] = None
            # longest first (qp, long scenarios) so the pool drains evenly
            order = sorted(specs, key=lambda s: -_cost(s))
            for s in order:
                futs[pool.submit(run_spec, s, root, model_path)] = s
            try:
                for f in as_completed(futs):
                    s = futs[f]
                    try:
                        res = f.result()
                    except BaseException as exc:  # noqa: BLE001 - a dead worker
                        if s is None:
                            res = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
                        else:
                            res = _dead(s, root, f"worker failed: {type(exc).__name__}: {exc}")
                    if s is None:
                        sweep_res = res
                        log("fig3 sweep " + ("done" if res.get("ok") else "FAILED"))
                    else:
                        records[s.key] = res
                        log(_line(res))
            except KeyboardInterrupt:
                interrupted = True
                for f in futs:
                    f.cancel()
                pool.shutdown(wait=False, cancel_futures=True)
                for s in specs:
                    records.setdefault(s.key, _dead(s, root, "not run: interrupted"))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return {s.key: records[s.key] for s in specs if s.key in records}, sweep_res, interrupted


def _get_ended(rec: dict):
    return (rec.get("summary") or {}).get("ended")


def _cost(s: RunSpec) -> float:
    over = s.override_dict()
    d = float(over.get("trajectory.duration", 10.0))
    return d * (3.0 if over.get("controller.method") in ("qp", "gp") else 1.0)


def _dead(s: RunSpec, root: Path, why: str) -> dict:
    return {
        "key": s.key,
        "spec": asdict(s),
        "out_dir": str(Path(root) / s.key),
        "extra": {},
        "wall_s": None,
        "error": why,
        "summary": {
            "scenario": s.scenario,
            "controller": s.override_dict().get("controller.method"),
            "ended": "error",
            "valid": False,
            "invalid_reason": why,
        },
    }


def _line(rec: dict) -> str:
    s = rec["summary"] or {}
    w = rec.get("wall_s")
    return (
        f"{rec['key']:<40} {s.get('ended', '?'):<10} valid={s.get('valid')}"
        + (f" ({s.get('invalid_reason')})" if not s.get("valid") else "")
        + (f"  {w:.1f} s" if w is not None else "")
    )
