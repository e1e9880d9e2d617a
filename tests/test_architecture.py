"""The layering the README's architecture section promises, read from the source's own imports.

- the estimator core (every module of ``stereovo`` but the CLI, the application layer and the
  benchmark entry points) imports neither those nor the simulator ``sim``;
- ``sim`` never imports ``stereovo`` (tests/sim/test_scenario.py checks it at run time);
- no import cycle among the modules of ``stereovo``, imports inside functions included.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUTER = {"stereovo.cli", "stereovo.app", "stereovo.bench",  # the layers above the core
         "stereovo.simulated",  # the bridge from the simulator's drives to the estimator
         "stereovo.campaign"}  # campaigns simulate their drives (sim) on Dask: the application layer


def module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports(path: Path) -> set[str]:
    """Every module a file imports, at any depth of its code (absolute names)."""
    pkg = module_name(path).rsplit(".", 1)[0] if path.name != "__init__.py" else module_name(path)
    return imports_of(path.read_text(), pkg)


def imports_of(source: str, pkg: str) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative import
                base = ".".join(pkg.split(".")[: len(pkg.split(".")) - node.level + 1] + ([base] if base else []))
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names)  # "from stereovo import cli"
    return out


def stereovo_modules() -> dict[str, set[str]]:
    mods = {module_name(p): imports(p) for p in sorted((REPO / "stereovo").rglob("*.py"))}
    known = set(mods)
    return {m: {i for i in deps if i in known and i != m} for m, deps in mods.items()} | {
        f"{m}#all": deps for m, deps in mods.items()
    }


def test_the_core_imports_neither_the_cli_nor_the_application_layer_nor_sim():
    mods = stereovo_modules()
    offenders = {}
    for m, deps in mods.items():
        if not m.endswith("#all") or m[:-4] in OUTER:
            continue
        bad = {d for d in deps if d in OUTER or d == "sim" or d.startswith("sim.")}
        if bad:
            offenders[m[:-4]] = sorted(bad)
    assert not offenders, offenders


def test_sim_never_imports_stereovo():
    offenders = {module_name(p): sorted(d for d in imports(p) if d == "stereovo" or d.startswith("stereovo."))
                 for p in sorted((REPO / "sim").rglob("*.py"))}
    assert not {m: d for m, d in offenders.items() if d}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of a module graph (module -> the modules it imports), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state and (cycle := visit(d)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (cycle := visit(m)):
            return cycle
    return None


def test_no_import_cycle_in_stereovo():
    graph = {m: deps for m, deps in stereovo_modules().items() if not m.endswith("#all")}
    # a package's __init__ that re-exports its modules is not a cycle with them
    graph = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in graph.items()}
    cycle = find_cycle(graph)
    assert cycle is None, " -> ".join(cycle)


def test_the_checks_can_fail():
    """Mutants: the cycle this layering removed (cli -> bench -> cli, through an import inside a
    function) is seen by both the import reader and the cycle search."""
    deps = imports_of("import typer\ndef f():\n    from stereovo.cli import run_drive\n", "stereovo")
    assert "stereovo.cli" in deps
    assert find_cycle({"stereovo.cli": {"stereovo.bench"}, "stereovo.bench": {"stereovo.cli"}}) is not None
    assert find_cycle({"stereovo.cli": {"stereovo.bench"}, "stereovo.bench": set()}) is None




def python_files_in(directory: Path = REPO / "tests") -> set[str]:
    return {p.stem for p in directory.glob("*.py") if p.stem != "conftest"}


def imports_between_test_files(directory: Path = REPO / "tests") -> set[tuple[str, str]]:
    """(importer, imported) pairs of the top-level test files (their shared code lives in conftest.py
    fixtures or in the package, e.g. stereovo/simulated.py)."""
    names = python_files_in(directory)
    out = set()
    for p in sorted(directory.glob("*.py")):
        for d in imports_of(p.read_text(), "tests"):
            top = d.split(".")[-1] if d.startswith("tests.") else d.split(".")[0]
            if top in names and top != p.stem:
                out.add((p.stem, top))
    return out


def test_no_test_file_imports_another():
    assert not imports_between_test_files()


def test_the_test_import_check_can_fail(tmp_path):
    """Mutant: a test file importing another (as tests/scenario_suite.py was imported) is seen."""
    (tmp_path / "test_a.py").write_text("import helper_suite as suite\n")
    (tmp_path / "helper_suite.py").write_text("X = 1\n")
    (tmp_path / "conftest.py").write_text("import pytest\n")
    assert imports_between_test_files(tmp_path) == {("test_a", "helper_suite")}
