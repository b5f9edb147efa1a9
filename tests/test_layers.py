"""The layer rule (docs/ARCHITECTURE.md): no module imports upward, no import cycle, by AST walk.

core < wire < agents < {sim, logs} < coordinator; sim and logs never import each other; core
imports only the standard library and numpy. Every import counts, also one inside a function.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("core", "wire", "agents", "sim", "logs", "coordinator")
# What each layer may import of the project (itself included).
ALLOWED: dict[str, frozenset[str]] = {
    "core": frozenset({"core"}),
    "wire": frozenset({"core", "wire"}),
    "agents": frozenset({"core", "wire", "agents"}),
    "sim": frozenset({"core", "wire", "agents", "sim"}),
    "logs": frozenset({"core", "wire", "agents", "logs"}),
    "coordinator": frozenset(LAYERS),
}
# Third-party packages the bottom layer may use (everything else there is the standard library).
CORE_THIRD_PARTY = frozenset({"numpy"})


def module_name(root: Path, path: Path) -> str:
    """``root/agents/logic/dfa.py`` -> ``tlswarm.agents.logic.dfa`` (packages end at __init__)."""
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(["tlswarm", *parts])


def imports_of(tree: ast.AST, name: str, is_package: bool) -> list[tuple[int, str, bool]]:
    """What ``name`` imports, absolute, with its line and whether it is surely a module (a
    ``from pkg import x`` may name a module pkg.x or an attribute); relative imports resolved."""
    found: list[tuple[int, str, bool]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name, True) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                package = name.split(".") if is_package else name.split(".")[:-1]
                package = package[: len(package) - (node.level - 1)]
                base = ".".join([*package, base]) if base else ".".join(package)
            found.append((node.lineno, base, True))
            found.extend((node.lineno, f"{base}.{alias.name}", False) for alias in node.names)
    return found


def project_modules(root: Path) -> dict[str, Path]:
    out: dict[str, Path] = {}
    for layer in LAYERS:
        for path in sorted((root / layer).rglob("*.py")):
            out[module_name(root, path)] = path
    return out


def layer_violations(root: Path) -> list[str]:
    """One line per upward import, forbidden third-party import in core, or import cycle."""
    modules = project_modules(root)
    graph: nx.DiGraph = nx.DiGraph()
    problems: list[str] = []
    for name, path in modules.items():
        layer = name.split(".")[1]
        graph.add_node(name)
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for line, target, certain in imports_of(tree, name, path.name == "__init__.py"):
            if not certain and f"tlswarm.{target}" not in modules and target not in modules:
                continue  # an attribute, not a module: its module is checked already
            where = f"{path.relative_to(root)}:{line}"
            top = target.split(".")[0]
            if top in LAYERS:
                problems.append(f"{where}: imports {target}; expected tlswarm.{target}")
            elif top == "tlswarm":
                parts = target.split(".")
                if len(parts) < 2 or parts[1] not in LAYERS:
                    continue
                if parts[1] not in ALLOWED[layer]:
                    problems.append(f"{where}: {layer} imports upward: {target}")
                if target in modules and target != name:
                    graph.add_edge(name, target)
            elif layer == "core" and top not in sys.stdlib_module_names | CORE_THIRD_PARTY:
                problems.append(f"{where}: core imports {top}; expected stdlib or numpy")
    for component in nx.strongly_connected_components(graph):
        if len(component) > 1:
            problems.append(f"import cycle: {' -> '.join(sorted(component))}")
    return sorted(set(problems))


def test_the_project_keeps_its_layers() -> None:
    problems = layer_violations(ROOT)
    assert not problems, "\n".join(problems)
    assert len(project_modules(ROOT)) > 80  # the walk saw the tree, not an empty folder


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for layer in LAYERS:
        (tmp_path / layer).mkdir()
        (tmp_path / layer / "__init__.py").write_text('"""x"""\n')
    for rel, text in files.items():
        (tmp_path / rel).write_text(text)
    return tmp_path


def test_an_upward_import_fails(tmp_path: Path) -> None:
    root = _tree(tmp_path, {"core/probe.py": "def f():\n    from tlswarm.agents import minds\n"})
    assert layer_violations(root) == ["core/probe.py:2: core imports upward: tlswarm.agents"]


def test_sim_and_logs_stay_apart(tmp_path: Path) -> None:
    root = _tree(tmp_path, {"sim/probe.py": "import tlswarm.logs.reader\n"})
    assert layer_violations(root) == ["sim/probe.py:1: sim imports upward: tlswarm.logs.reader"]


def test_a_cycle_fails(tmp_path: Path) -> None:
    root = _tree(
        tmp_path,
        {"wire/a.py": "from tlswarm.wire import b\n", "wire/b.py": "import tlswarm.wire.a\n"},
    )
    assert layer_violations(root) == ["import cycle: tlswarm.wire.a -> tlswarm.wire.b"]


def test_the_bottom_layer_takes_no_third_party_package(tmp_path: Path) -> None:
    root = _tree(tmp_path, {"core/probe.py": "import json\nimport numpy\nimport zenoh\n"})
    assert layer_violations(root) == [
        "core/probe.py:3: core imports zenoh; expected stdlib or numpy"
    ]


def test_a_bare_name_fails(tmp_path: Path) -> None:
    root = _tree(tmp_path, {"agents/probe.py": "from wire.messages import Obs\n"})
    assert layer_violations(root) == [
        "agents/probe.py:1: imports wire.messages; expected tlswarm.wire.messages"
    ]


def class_clashes(root: Path) -> list[str]:
    """Top-level classes defined twice in one package (folder): one name, one meaning."""
    seen: dict[tuple[Path, str], Path] = {}
    clashes: list[str] = []
    for path in sorted(p for layer in LAYERS for p in (root / layer).rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in tree.body:
            if isinstance(node, ast.ClassDef):
                key = (path.parent, node.name)
                if key in seen:
                    first = seen[key].relative_to(root)
                    clashes.append(f"class {node.name}: {first} and {path.relative_to(root)}")
                seen.setdefault(key, path)
    return clashes


def test_no_two_classes_of_one_name_in_a_package() -> None:
    assert not class_clashes(ROOT), "\n".join(class_clashes(ROOT))


def test_a_class_clash_is_found(tmp_path: Path) -> None:
    root = _tree(
        tmp_path, {"wire/a.py": "class Policy:\n    pass\n", "wire/b.py": "class Policy: ..."}
    )
    assert class_clashes(root) == ["class Policy: wire/a.py and wire/b.py"]
