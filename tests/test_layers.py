"""The layout: a folder is a layer, and a module imports only from its own layer and
the layers below it (docs/architecture.md, "Layers"). Imports inside functions count."""

import ast
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit

PACKAGE = Path(__file__).resolve().parent.parent / "rollobs_app"
# lowest first; a module may import its own layer and any layer before it
LAYERS = ("errors", "core", "models", "scenario", "io", "sweep", "dashboard", "bench", "cli")
FREE = {"__init__", "__main__"}  # the package's own face and entry point


def layer_of(module: str) -> str:
    return module.split(".")[1] if "." in module else module


def imports(path: Path, module: str) -> set[str]:
    """The rollobs_app modules (or packages) that ``path`` imports."""
    pkg = module.split(".")[:-1] if path.name != "__init__.py" else module.split(".")
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = pkg[: len(pkg) - node.level + 1] if node.level else []
            target = ".".join(base + (node.module.split(".") if node.module else []))
            names = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
            out.update(n for n in names if n.startswith("rollobs_app."))
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("rollobs_app."))
    return out


def known(target: str, mods: dict[str, Path]) -> str:
    """A module or package of ``mods``: ``target`` itself, or what holds the name it imports."""
    return target if target in mods else target.rpartition(".")[0]


def modules() -> dict[str, Path]:
    out = {}
    for f in PACKAGE.rglob("*.py"):
        parts = f.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def test_every_module_imports_only_its_own_layer_and_those_below():
    bad = []
    mods = modules()
    for module, path in mods.items():
        layer = layer_of(module)
        if layer in FREE or module == "rollobs_app":
            continue
        assert layer in LAYERS, f"{module}: a folder that is no layer ({LAYERS})"
        for target in imports(path, module):
            target = known(target, mods)
            t = layer_of(target)
            if t in FREE or target == "rollobs_app":
                continue
            if LAYERS.index(t) > LAYERS.index(layer):
                bad.append(f"{module} imports {target}")
    assert not bad, bad


def test_no_module_imports_the_command_line():
    bad = [
        f"{m} imports {t}"
        for m, p in modules().items()
        if layer_of(m) not in ("cli", "__main__")
        for t in imports(p, m)
        if layer_of(t) == "cli"
    ]
    assert not bad, bad


def test_no_import_cycles():
    mods = modules()
    graph = {m: {known(t, mods) for t in imports(p, m)} - {m} for m, p in mods.items()}
    graph["rollobs_app"] = set()  # the package face (version only)
    seen, stack, cycles = set(), [], []

    def visit(m):
        if m in stack:
            cycles.append(stack[stack.index(m) :] + [m])
            return
        if m in seen:
            return
        seen.add(m)
        stack.append(m)
        for t in sorted(graph.get(m, ())):
            visit(t)
        stack.pop()

    for m in sorted(graph):
        visit(m)
    assert not cycles, cycles[0]


def test_only_io_rrd_imports_rerun_and_only_the_dashboard_imports_viser():
    for module, path in modules().items():
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text)
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {
            n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module and not n.level
        }
        if "rerun" in names:
            assert module.startswith("rollobs_app.io.rrd"), module
        if "viser" in names:
            assert module.startswith(("rollobs_app.dashboard", "rollobs_app.bench")), module
        if "argparse" in names:
            assert module.startswith("rollobs_app.cli"), module
