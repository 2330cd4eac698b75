"""Dependencies point one way (DESIGN.md): capture code never reaches into training or evaluation, and no two
modules import each other, even through others or from inside a function."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mghdata", "dataset_tools", "train", "eval")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for package in PACKAGES for p in (ROOT / package).rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """First-party modules ``path`` imports anywhere in it (top level or inside functions)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        found |= {t for t in targets if t in known and t != name}
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, set(modules)) for name, path in modules.items()}


def _layer(module: str) -> str:
    if module == "mghdata.cli" or module.startswith("mghdata.cli."):
        return "cli"
    if module.startswith("eval.studies"):
        return "studies"
    return module.split(".")[0]


ALLOWED = {
    "mghdata": {"mghdata"},
    "dataset_tools": {"mghdata", "dataset_tools"},
    "train": {"mghdata", "dataset_tools", "train"},
    "eval": {"mghdata", "dataset_tools", "train", "eval"},
    "studies": {"mghdata", "dataset_tools", "train", "eval", "studies"},
    "cli": {"mghdata", "dataset_tools", "train", "eval", "studies", "cli"},
}


def test_each_layer_imports_only_the_layers_below_it() -> None:
    wrong = [f"{m} -> {t}" for m, targets in _graph().items() for t in sorted(targets)
             if _layer(t) not in ALLOWED[_layer(m)]]
    assert not wrong, "imports against the layering:\n" + "\n".join(wrong)


def test_there_is_no_import_cycle() -> None:
    graph = _graph()
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                pytest.fail("import cycle: " + " -> ".join(path[path.index(nxt):] + [nxt]))
            if nxt not in state:
                visit(nxt)
        path.pop()
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module)


def test_the_checker_sees_imports_inside_functions(tmp_path: Path) -> None:
    """The graph must count a deferred import: that is how the old cycles hid."""
    source = tmp_path / "m.py"
    source.write_text("def f():\n    from train.gan import train\n    import eval.report\n")
    assert _imports("mghdata.x", source, {"train.gan", "eval.report"}) == {"train.gan", "eval.report"}
