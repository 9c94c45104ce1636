"""The package layers hold: imports point down the list of layers only, and the analytical
model never loads MuJoCo."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "mjspace"
# A module may import from its own layer's package and from the layers before it.
LAYERS = ["errors", "robot", "model", "scenario", "control", "recorders", "sim", "paper", "bench", "cli"]


def _imports(path: Path) -> set[str]:
    """First-level mjspace packages imported by a module (relative or absolute imports)."""
    rel = path.relative_to(PKG.parent).with_suffix("").parts  # ("mjspace", "sim", "loop")
    pkg = rel[:-1] if path.name != "__init__.py" else rel[:-1]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = list(pkg[: len(pkg) - node.level + 1])
                parts = base + (node.module.split(".") if node.module else [])
                if len(parts) == 1:  # "from .. import x": x are modules or packages of mjspace
                    out.update(a.name for a in node.names)
                else:
                    out.add(parts[1])
            elif node.module and node.module.split(".")[0] == "mjspace" and "." in node.module:
                out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("mjspace."))
    return out


def test_imports_point_down_the_layers():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        if path.parent == PKG and path.name == "__init__.py":
            continue  # the top-level re-exports sit above every layer
        layer = path.relative_to(PKG).parts[0].removesuffix(".py")
        assert layer in LAYERS, f"{path}: not in a known layer; add it to LAYERS"
        for dep in _imports(path):
            if dep in LAYERS and LAYERS.index(dep) > LAYERS.index(layer):
                bad.append(f"{path.relative_to(PKG.parent)} ({layer}) imports {dep}")
    assert not bad, "\n".join(bad)


def test_model_does_not_import_mujoco():
    code = "import sys, mjspace.model, mjspace.robot, mjspace.scenario; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
