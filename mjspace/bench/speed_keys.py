"""The bench's figures of issue 18: each packaged scenario at full length with both logs on,
every control step (bench and in the loop, each solver) as a ratio to mink's, the step on the
numpy evaluator beside the compiled one."""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

PACKAGED = ("circle", "sine", "self_motion")


def packaged_logs_on() -> dict:
    """Each packaged scenario, full length, through the runner with both logs on: its
    real-time factor and the median control step inside that loop [us] (None if unavailable);
    and the circle again with the loop's bookkeeping always in the loop's thread ("circle_one_thread")
    and always on the log worker's thread ("circle_log_thread"), where the packaged runs let
    sim.log_worker.ThreadGate choose as they go (the same results each way)."""
    try:
        from ..scenario.toml_io import load_scenario
        from ..sim.runner import execute
    except Exception:  # noqa: BLE001 - reported as missing figures
        return {}
    out: dict[str, dict | None] = {}
    with tempfile.TemporaryDirectory(prefix="mjspace-bench-") as tmp:
        for name, thread in [*((n, None) for n in PACKAGED), ("circle", False), ("circle", True)]:
            key = name if thread is None else f"{name}_{'log' if thread else 'one'}_thread"
            try:
                o = execute(load_scenario(name), Path(tmp) / key, mcap=True, rerun=True, log_thread=thread)
            except Exception:  # noqa: BLE001
                out[key] = None
                continue
            out[key] = {
                "rtf": o.result.sim_time / o.result.wall_time,
                "control_step_median_us": o.summary["timing"]["control_step_median_us"],
            }
    return out


def speed_keys(by: dict, in_loop_us: dict, mink: dict | None, packaged: dict, evaluators: tuple[dict, dict]) -> dict:
    """by: the bench's step timings by solver ("daqp", "osqp"; their ["step"]["median_us"]);
    in_loop_us: the median control step inside the closed loop [us] by solver; mink: the mink
    step's timings (None: not measured): its warm step timed taking turns with ours
    ("median_us"), after the plant's substeps ("after_plant"), and beside each solver's closed
    loop ("beside_loop": solver -> median [us] of the steps timed just before and after it);
    packaged: packaged_logs_on()'s result; evaluators: the
    default solver's step timings on the scenario's evaluator and on the numpy one (evaluator_keys)."""
    mink_us = mink["median_us"] if mink else None

    def ratio(us: float | None) -> float | None:
        return (us / mink_us) if mink_us and us is not None else None

    # The loop's cache conditions on both sides: each step timed right after the plant's substeps
    # of one control period, ours and mink's taking turns (bench._side_by_side).
    mink_after = mink["after_plant"]["median_us"] if mink else None
    out: dict = {"mink_step_after_plant_median_us": mink_after}
    # The closed loop's step against mink's timed just before and after that loop ran.
    beside = mink["beside_loop"] if mink else {}
    out["mink_step_beside_loop_median_us"] = beside or None
    for s in ("daqp", "osqp"):
        out[f"ratio_to_mink_{s}"] = ratio(by[s]["step"]["median_us"])
        out[f"closed_loop_control_step_{s}_median_us"] = in_loop_us[s]
        out[f"closed_loop_ratio_to_mink_{s}"] = (in_loop_us[s] / beside[s]) if beside.get(s) else None
        after = by[s]["step_after_plant"]["median_us"]
        out[f"control_step_after_plant_{s}_median_us"] = after
        out[f"ratio_to_mink_after_plant_{s}"] = (after / mink_after) if mink_after else None
        out[f"closed_loop_ratio_to_mink_after_plant_{s}"] = (in_loop_us[s] / mink_after) if mink_after else None
    for n in PACKAGED:
        p = packaged.get(n)
        out[f"rtf_logs_on_{n}"] = p["rtf"] if p else None
        out[f"closed_loop_control_step_{n}_median_us"] = p["control_step_median_us"] if p else None
    for way in ("one", "log"):  # the circle with no log thread / with it, the same run otherwise
        p = packaged.get(f"circle_{way}_thread")
        out[f"rtf_logs_on_circle_{way}_thread"] = p["rtf"] if p else None
    return {**out, **evaluator_keys(*evaluators)}


def packaged_rows(r: dict, f: Callable[[float | None, str], str]) -> list[tuple[str, str, str]]:
    """The bench table's rows of the packaged runs' keys (f formats a figure with its unit)."""
    step = "closed_loop_control_step_{}_median_us"
    rows = [
        (f"RTF logs on, {n} (full length)", f(r[f"rtf_logs_on_{n}"], "x"), f(r[step.format(n)], " us"))
        for n in PACKAGED
    ]
    one, log = (f(r[f"rtf_logs_on_circle_{w}_thread"], "x") for w in ("one", "log"))
    return [*rows, ("  circle without / with the log thread", one, log)]


def evaluator_keys(default: dict, numpy_steps: dict) -> dict:
    """default, numpy_steps: the bench's step timings on the scenario's evaluator and on the numpy
    one (each part's ["median_us"]); the numpy figures [us] and each part's speedup."""
    out: dict = {}
    for part in ("step", "model", "gradient"):
        key = "control_step" if part == "step" else part
        us = numpy_steps[part]["median_us"]
        out[f"{key}_numpy_evaluator_median_us"] = us
        out[f"{key}_evaluator_speedup"] = us / default[part]["median_us"]
    return out
