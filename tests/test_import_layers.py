"""The import layers of the ``flightsamp`` package, read from the source with :mod:`ast` (nothing is imported).

Every ``import`` and ``from … import`` statement counts, at module level and inside functions (a lazy import is still a
dependency). Two rules: only the command line (``flightsamp/cli/``) imports the simulator package ``flightsamp.sim`` (the
``sim/`` folder); and the
modules of ``flightsamp`` import each other without a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "flightsamp"



def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imported_names(path: Path, module: str) -> list[tuple[str, int]]:
    """(absolute dotted name, line) of every import statement of ``path``; ``from A import b`` gives ``A.b`` (a
    module if ``A.b`` is one, else the name ``b`` of ``A``)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                head = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(head + ([node.module] if node.module else []))
            names += [(f"{base}.{a.name}", node.lineno) for a in node.names]
    return names


def import_graph() -> dict[str, set[str]]:
    """module → the flightsamp modules it imports (the target module itself, not the packages above it)."""
    mods = _modules()
    graph = {}
    for module, path in mods.items():
        targets = set()
        for name, _ in _imported_names(path, module):
            while name and name not in mods:   # A.b where b is a function or class of A: the module A
                name = name.rpartition(".")[0]
            if name.startswith("flightsamp"):
                targets.add(name)
        targets.discard(module)
        graph[module] = targets
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """The strongly connected components of more than one module (Tarjan), each sorted, in sorted order."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(tuple(sorted(comp)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(cycles)


def test_only_the_command_line_imports_the_simulator():
    offenders = []
    for module, path in _modules().items():
        if module == "flightsamp.cli" or module.startswith("flightsamp.cli."):
            continue
        for name, line in _imported_names(path, module):
            if name == "flightsamp.sim" or name.startswith("flightsamp.sim."):
                offenders.append(f"{path.relative_to(ROOT)}:{line}: {name}")
    assert not offenders, "outside flightsamp/cli, flightsamp imports the simulator: " + "; ".join(sorted(set(offenders)))


def test_the_flightsamp_modules_import_each_other_without_a_new_cycle():
    new = import_cycles(import_graph())
    assert not new, "import cycles: " + "; ".join(" ↔ ".join(c) for c in new)


def test_the_graph_sees_function_level_imports_and_finds_a_cycle(tmp_path):
    """The reader on a planted pair of modules: a lazy import inside a function closes a cycle that is reported."""
    global ROOT, PACKAGE
    pkg = tmp_path / "flightsamp" / "cli"
    pkg.mkdir(parents=True)
    for f in (tmp_path / "flightsamp" / "__init__.py", pkg / "__init__.py"):
        f.write_text("")
    (pkg / "a.py").write_text("from flightsamp.cli.b import thing\nimport flightsamp.sim.sitl\n")  # the CLI may import sim
    (pkg / "b.py").write_text("def thing():\n    from . import a\n    return a\n")
    (tmp_path / "flightsamp" / "core.py").write_text("def f():\n    import flightsamp.sim.sitl\n")
    saved = ROOT, PACKAGE
    ROOT, PACKAGE = tmp_path, tmp_path / "flightsamp"
    try:
        assert import_cycles(import_graph()) == [("flightsamp.cli.a", "flightsamp.cli.b")]
        with pytest.raises(AssertionError, match=r"flightsamp/core.py:2: flightsamp.sim.sitl") as e:
            test_only_the_command_line_imports_the_simulator()
        assert "cli/a.py" not in str(e.value), e.value  # the command line's own import of the simulator is allowed
    finally:
        ROOT, PACKAGE = saved


def test_every_project_import_names_something_that_exists():
    """Every ``from flightsamp… import name`` in flightsamp/, sim/ and tools/, lazy ones
    inside functions included (collection never runs those), names a module or attribute that exists: a moved or
    renamed module cannot leave a dangling import behind."""
    import importlib

    missing = []
    for folder in ("flightsamp", "sim", "tools"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
                if not (isinstance(node, ast.ImportFrom) and node.level == 0 and node.module
                        and node.module.split(".")[0] == "flightsamp"):
                    continue
                where = f"{path.relative_to(ROOT)}:{node.lineno}"
                try:
                    module = importlib.import_module(node.module)
                except ImportError as e:
                    missing.append(f"{where}: {node.module} ({e})")
                    continue
                for alias in node.names:
                    if alias.name != "*" and not hasattr(module, alias.name):
                        try:
                            importlib.import_module(f"{node.module}.{alias.name}")
                        except ImportError:
                            missing.append(f"{where}: {node.module}.{alias.name}")
    assert not missing, "dangling imports: " + "; ".join(missing)
