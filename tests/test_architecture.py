"""The package layers hold: imports point down the list of layers only, and the analytical
model never loads MuJoCo."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "mjspace"
# A module may import from its own layer's package and from the layers before it.
LAYERS = [
    "errors", "robot", "model", "scenario", "control", "recorders", "sim", "viz", "testing", "sweep", "paper", "bench", "cli"
]  # fmt: skip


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
        if path.parent == PKG and path.name in ("__init__.py", "__main__.py"):
            continue  # the top-level re-exports and `python -m mjspace` sit above every layer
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


def test_no_module_uses_another_modules_private_names():
    """`from m import _x` and `obj._x` (obj not self or cls) are how one module reaches into
    another's privates; a name another module needs is public."""
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                bad += [f"{path.name}:{node.lineno} imports {a.name}" for a in node.names if _private(a.name)]
            elif isinstance(node, ast.Attribute) and _private(node.attr):
                if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                    bad.append(f"{path.name}:{node.lineno} uses {ast.unparse(node)}")
    assert not bad, "\n".join(bad)


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def test_name_lists_match_their_registries():
    """scenario.names holds the one list of each set of names; the registries implement them."""
    from mjspace.control.compositions import COMPOSITIONS
    from mjspace.control.solvers import SOLVERS
    from mjspace.paper.claims import METHODS
    from mjspace.scenario import names
    from mjspace.scenario.schema import TABLES
    from mjspace.scenario.trajectories import KINDS

    assert set(COMPOSITIONS) == set(names.METHODS) == set(METHODS)
    assert set(SOLVERS) == set(names.SOLVERS)
    assert TABLES["trajectory"][1]["kind"].choices == tuple(KINDS)
    assert TABLES["controller"][1]["method"].choices == names.METHODS


MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80  # tables of data live in module-level constants, not in functions


def test_modules_and_functions_stay_small():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        src = path.read_text()
        rel = path.relative_to(PKG.parent)
        if src.count("\n") > MAX_MODULE_LINES:
            bad.append(f"{rel}: {src.count(chr(10))} lines > {MAX_MODULE_LINES}")
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    bad.append(f"{rel}:{node.lineno} {node.name}: {n} lines > {MAX_FUNCTION_LINES}")
    assert not bad, "\n".join(bad)


def test_public_functions_are_typed():
    """Every public function and public method of a public class annotates its arguments and return."""
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        tree = ast.parse(path.read_text())
        classes = [c for c in tree.body if isinstance(c, ast.ClassDef) and not c.name.startswith("_")]
        for node in tree.body + [m for c in classes for m in c.body]:
            if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
                args = [a for a in node.args.args + node.args.kwonlyargs if a.arg not in ("self", "cls")]
                missing = [a.arg for a in args if a.annotation is None] + (["return"] if node.returns is None else [])
                if missing:
                    bad.append(f"{path.relative_to(PKG.parent)}:{node.lineno} {node.name}: {', '.join(missing)}")
    assert not bad, "\n".join(bad)


def test_the_top_level_exports_resolve():
    import mjspace

    assert [n for n in mjspace.__all__ if getattr(mjspace, n, None) is None] == []
