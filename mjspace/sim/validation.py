"""Momentum-conservation validation: MuJoCo (the plant) judged against the analytical model.

Per control step the loop records (see loop.py):
- P, L of the whole system from MuJoCo (``mj_subtreeVel``: P = total mass x velocity of the
  centre of mass, L about the system's centre of mass), and the same from the analytical
  model at the plant's state (base twist, joint rates and the target's own measured twist);
- the base twist predicted by Eq. 4, -H_bc^-1 H_mc thetadot (target rigid with arm 0,
  zero momentum), beside the plant's base twist;
- the weld violation.

Budgets (defaults; all measured figures in the README):
- |P| <= 1e-6 kg m/s and |L| <= 1e-5 N m s at every step of the run (the run starts with
  zero momentum, so this is the drift);
- model vs plant momentum: |h_plant - h_model| <= 1e-9 relative to |H_bc xdot_b|, the
  momentum the base's twist carries (the total is zero, so it cannot be the scale);
- predicted base twist: max |pred - actual| <= 1 % of the peak |actual|;
- weld violation <= 1e-6 m and 1e-4 rad (the rigid grasp the analytical model assumes;
  the predicted-base-twist check shows what a larger violation costs).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Budgets", "Check", "validate_trace", "format_checks"]


@dataclass(frozen=True)
class Budgets:
    P: float = 1e-6  # [kg m/s]
    L: float = 1e-5  # [N m s]
    model_vs_plant: float = 1e-9  # relative
    base_twist: float = 0.01  # relative to the peak base twist
    weld_pos: float = 1e-6  # [m]
    weld_rot: float = 1e-4  # [rad]


@dataclass
class Check:
    name: str
    value: float
    budget: float
    unit: str
    passed: bool
    where: str = ""  # step at which the worst value occurred

    def to_dict(self) -> dict:
        return asdict(self)


def _worst(x: np.ndarray) -> tuple[float, int]:
    if x.size == 0:
        return float("nan"), -1
    i = int(np.nanargmax(x))
    return float(x[i]), i


def validate_trace(rows: dict[str, np.ndarray], budgets: Budgets = Budgets()) -> list[Check]:
    """Pass/fail checks from a run's per-step arrays (Trace.rows or a timeseries.npz)."""
    g = lambda k: np.asarray(rows[k], dtype=float)  # noqa: E731
    hp, hm = g("momentum_plant"), g("momentum_model")
    scale = g("momentum_scale")
    bt, bp = g("base_twist"), g("base_twist_pred")
    checks = []
    v, i = _worst(np.linalg.norm(hp[:, :3], axis=1))
    checks.append(Check("linear momentum |P| (plant)", v, budgets.P, "kg m/s", v <= budgets.P, f"step {i}"))
    v, i = _worst(np.linalg.norm(hp[:, 3:], axis=1))
    checks.append(
        Check("angular momentum |L| about the COM (plant)", v, budgets.L, "N m s", v <= budgets.L, f"step {i}")
    )
    rel = np.linalg.norm(hp - hm, axis=1) / np.maximum(scale, 1e-12)
    moving = scale > 1e-9  # at rest both are ~0 and the ratio means nothing
    rel = np.where(moving, rel, 0.0)
    v, i = _worst(rel)
    checks.append(
        Check(
            "model vs plant momentum (relative to |H_bc xdot_b|)",
            v,
            budgets.model_vs_plant,
            "-",
            v <= budgets.model_vs_plant,
            f"step {i}",
        )
    )
    peak = float(np.max(np.linalg.norm(bt, axis=1))) if len(bt) else 0.0
    err = np.linalg.norm(bt - bp, axis=1)
    v, i = _worst(err / peak if peak > 0 else err * 0.0)
    checks.append(
        Check(
            "predicted base twist (relative to its peak)",
            v,
            budgets.base_twist,
            "-",
            v <= budgets.base_twist,
            f"step {i}",
        )
    )
    if "base_twist_pred_controller" in rows:
        # The same prediction with the controller's own momentum model: it differs from the
        # line above only when the controller's model leaves the target out.
        err_c = np.linalg.norm(bt - g("base_twist_pred_controller"), axis=1)
        v, i = _worst(err_c / peak if peak > 0 else err_c * 0.0)
        checks.append(
            Check(
                "controller model's predicted base twist (relative to peak)",
                v,
                budgets.base_twist,
                "-",
                v <= budgets.base_twist,
                f"step {i}",
            )
        )
    v, i = _worst(g("weld_err_pos"))
    checks.append(Check("weld violation, position", v, budgets.weld_pos, "m", v <= budgets.weld_pos, f"step {i}"))
    v, i = _worst(g("weld_err_rot"))
    checks.append(Check("weld violation, rotation", v, budgets.weld_rot, "rad", v <= budgets.weld_rot, f"step {i}"))
    return checks


def format_checks(checks: list[Check]) -> str:
    w = max(len(c.name) for c in checks)
    lines = [f"{'check':<{w}}  {'value':>11}  {'budget':>9}  unit     verdict  worst at"]
    for c in checks:
        lines.append(
            f"{c.name:<{w}}  {c.value:11.3e}  {c.budget:9.1e}  {c.unit:<7}  "
            f"{'pass' if c.passed else 'FAIL':<7}  {c.where}"
        )
    return "\n".join(lines)
