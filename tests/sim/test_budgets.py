"""The budgets are measured figures times stated margins, and the README shows them as stored."""

from __future__ import annotations

import json
import re
from pathlib import Path

from mjspace.sim.budgets import CONTROLLERS, MARGINS, SCENARIOS, _round_up
from mjspace.sim.validation import BUDGETS_FILE, Budgets

README = Path(__file__).resolve().parents[2] / "README.md"
ROWS = {"P": "linear momentum", "L": "angular momentum", "model_vs_plant": "model vs plant momentum",
        "base_twist": "predicted base twist", "weld_pos": "weld violation, position",
        "weld_rot": "weld violation, rotation"}


def test_every_budget_is_margin_times_measured():
    data = json.loads(BUDGETS_FILE.read_text())["budgets"]
    assert set(data) == set(Budgets.names()) == set(MARGINS)
    runs = {f"{s}-{c}" for s in SCENARIOS for c in CONTROLLERS}
    for key, b in data.items():
        assert b["margin"] == MARGINS[key] <= 100
        assert b["measured_on"] in runs and 0 < b["measured"]
        assert b["budget"] == _round_up(b["margin"] * b["measured"])
        assert getattr(Budgets(), key) == b["budget"]


def test_readme_table_shows_budget_margin_and_measured():
    text = README.read_text()
    data = json.loads(BUDGETS_FILE.read_text())["budgets"]
    for key, row in ROWS.items():
        line = next(ln for ln in text.splitlines() if ln.startswith(f"| {row}") and "x |" in ln)
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]  # "\|P\|" is one cell
        budget = float(re.match(r"[0-9.e+-]+", cells[1]).group(0))
        assert budget == data[key]["budget"], (key, cells)
        assert cells[2] == f"{data[key]['margin']:g}x"
        assert float(cells[3].split()[0]) == float(f"{data[key]['measured']:.3g}")
