"""The QP controller with OSQP and with DAQP on the same task terms, side by side; its step in parts.

Each backend's controller is warm-started along the same sequence of terms (recorded from a
closed loop): the time per step (building the problems, the solves, the command), the solver
iterations per step (median, p95, max, per decade), solves per step, capped and failed solves,
fallback and relaxed steps, and how far the two backends' commands are apart.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .timing import ns, stats, time_sequence

if TYPE_CHECKING:
    from ..control import TaskModel

__all__ = ["compare_backends", "qp_parts", "backend_rows", "COUNTS", "BACKENDS"]

BACKENDS = ("osqp", "daqp")
COUNTS = (  # per backend, in the bench's JSON as f"{backend}_{key}"
    "iterations_median",
    "iterations_p95",
    "iterations_max",
    "iterations_histogram",
    "solves_per_step",
    "capped",
    "failed",
    "fallback",
    "relaxed",
)


def _with_solver(task: TaskModel, solver: str) -> TaskModel:
    """The same task model with another QP solver setting (a shallow copy: the model is shared)."""
    t = copy.copy(task)
    t.settings = dataclasses.replace(task.settings, solver=solver)
    return t


def _histogram(it: np.ndarray) -> dict:
    """Iterations per step in decades: {"<=10": k, "<=100": k, ...}."""
    counts, lo = {}, -1.0
    for e in (10, 100, 1000, 10000, 100000):
        counts[f"<={e}"] = int(((it > lo) & (it <= e)).sum())
        lo = e
    return counts


def compare_backends(task: TaskModel, terms: Sequence, repeats: int) -> dict:
    """{backend: {timings and COUNTS}, "agreement_max_abs_rad_s", "agreement_median_abs_rad_s",
    "status_disagreements"} for the QP controller of `task` on `terms` (TaskTerms, in order)."""
    from ..control import make_controller

    res: dict = {}
    cmds = {}
    for name in BACKENDS:
        ctrl = make_controller(_with_solver(task, name))
        out = [ctrl(t) for t in terms]  # one pass for the per-step counts ...
        it = np.array([c.iterations for c in out], dtype=float)
        timed = time_sequence(make_controller(_with_solver(task, name)), terms, repeats, warm=0)  # ... one timed
        res[name] = {
            **stats(timed),
            "iterations_median": float(np.median(it)),
            "iterations_p95": float(np.percentile(it, 95)),
            "iterations_max": int(it.max()),
            "iterations_histogram": _histogram(it),
            "solves_per_step": float(np.mean([c.solves for c in out])),
            "capped": int(sum(c.capped for c in out)),
            "failed": int(sum(c.failed for c in out)),
            "fallback": int(sum(c.status == "fallback" for c in out)),
            "relaxed": int(sum(c.status == "relaxed" for c in out)),
        }
        cmds[name] = out
    pairs = list(zip(cmds["osqp"], cmds["daqp"]))
    d = [float(np.abs(a.thetadot - b.thetadot).max()) for a, b in pairs]
    res["agreement_max_abs_rad_s"] = max(d)
    res["agreement_median_abs_rad_s"] = float(np.median(d))
    res["status_disagreements"] = int(sum(a.status != b.status for a, b in pairs))
    return res


def qp_parts(ctrl: Any, terms: Sequence, repeats: int) -> dict:
    """The QP controller's step split by timing its own calls: building the problems it builds, the
    solves it makes (both summed per step), and the rest (choosing, clipping, the command's miss).
    ctrl: a QPController made for this (its builders and backends are wrapped in clocks)."""
    parts: dict[str, list[int]] = {"qp_build": [], "qp_solve": [], "command_split_clip_miss": []}
    spent = {"qp_build": 0, "qp_solve": 0}

    def clocked(fn, key):
        def call(arg):
            t0 = ns()
            r = fn(arg)
            spent[key] += ns() - t0
            return r

        return call

    ctrl.builder, ctrl.relaxed_builder = clocked(ctrl.builder, "qp_build"), clocked(ctrl.relaxed_builder, "qp_build")
    ctrl.backend.solve = clocked(ctrl.backend.solve, "qp_solve")
    ctrl.relaxed_backend.solve = clocked(ctrl.relaxed_backend.solve, "qp_solve")
    for k in range(repeats + 1):  # the first pass warms up
        for t in terms:
            spent["qp_build"] = spent["qp_solve"] = 0
            t0 = ns()
            ctrl(t)
            total = ns() - t0
            if k:
                parts["qp_build"].append(spent["qp_build"])
                parts["qp_solve"].append(spent["qp_solve"])
                parts["command_split_clip_miss"].append(total - spent["qp_build"] - spent["qp_solve"])
    return {key: stats(v) for key, v in parts.items()}


def backend_rows(r: dict, b: str, f: Callable[..., str]) -> list[tuple[str, str, str]]:
    """The table's rows for one backend's QP controller on the recorded terms."""
    B = b.upper()
    return [
        (f"QP with {B} (build + solves + command)", f(r[f"{b}_solve_median_us"]), f(r[f"{b}_solve_p95_us"])),
        (
            f"  {B} iterations per step: median / p95 / max",
            f"{r[f'{b}_iterations_median']:.0f} / {r[f'{b}_iterations_p95']:.0f} / {r[f'{b}_iterations_max']}",
            f"per decade {r[f'{b}_iterations_histogram']}",
        ),
        (
            f"  {B} solves per step; capped, failed, fallback",
            f"{r[f'{b}_solves_per_step']:.3f}",
            f"{r[f'{b}_capped']}, {r[f'{b}_failed']}, {r[f'{b}_fallback']} ({r[f'{b}_relaxed']} relaxed steps)",
        ),
    ]
