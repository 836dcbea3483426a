"""The package's layout obeys docs/ARCHITECTURE.md: each sub-package imports only what its row in
the dependency table allows (function-level imports included), no module-level import cycle, and
no two modules import each other (function-level imports included)."""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pifhands"
ARCHITECTURE = ROOT / "docs" / "ARCHITECTURE.md"
#: modules directly in pifhands/ that any sub-package may import
SHARED = {"errors"}


def allowed_table() -> dict[str, set[str]]:
    """`| sub-package | may import |` rows between the dependency-table markers of ARCHITECTURE.md."""
    text = ARCHITECTURE.read_text()
    block = text.split("<!-- dependency-table -->")[1]
    table = {}
    for line in block.splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) != 2 or not re.fullmatch(r"[a-z_]+", cells[0]) or cells[0] == "sub":
            continue
        table[cells[0]] = {c.strip().strip("`") for c in cells[1].split(",") if c.strip() not in ("", "–", "-")}
    return table


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> list[tuple[str, bool]]:
    """(imported pifhands module or name, at module level) for every import in a file."""
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body}
    for n in tree.body:  # imports under module-level if/try still run at import time
        if isinstance(n, (ast.If, ast.Try)):
            top.update(id(c) for c in ast.walk(n))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}: relative import; the package uses absolute imports"
            if node.module and node.module.split(".")[0] == "pifhands":
                for alias in node.names:
                    out.append((f"{node.module}.{alias.name}", id(node) in top))
        elif isinstance(node, ast.Import):
            out += [(a.name, id(node) in top) for a in node.names if a.name.split(".")[0] == "pifhands"]
    return out


def sub_package(dotted: str) -> str | None:
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 else None


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for p in PACKAGE.rglob("*.py")}


def test_dependency_table_is_complete_and_acyclic():
    table = allowed_table()
    subs = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert set(table) == subs, f"ARCHITECTURE.md table rows {sorted(table)} != sub-packages {sorted(subs)}"
    for sub, allowed in table.items():
        assert allowed <= subs | SHARED, (sub, allowed - subs - SHARED)
    # a layered table: repeatedly remove rows whose imports are all removed
    left = dict(table)
    while left:
        leaves = [s for s, allowed in left.items() if not (allowed & set(left))]
        assert leaves, f"the dependency table has a cycle among {sorted(left)}"
        for s in leaves:
            del left[s]


def test_sub_packages_import_only_what_the_table_allows():
    table = allowed_table()
    modules = all_modules()
    bad = []
    for name, path in modules.items():
        own = sub_package(name)
        if own is None or own not in table:  # pifhands/__init__, __main__, errors: the top level
            continue
        for target, _ in imports_of(path):
            other = sub_package(target)
            if other is None or other == own or other in SHARED:
                continue
            if target.split(".")[1] not in table:  # pifhands.__version__ and the like
                continue
            if other not in table[own]:
                bad.append(f"{name} imports {target} ({own} -> {other})")
    assert not bad, "imports the table in docs/ARCHITECTURE.md does not allow:\n" + "\n".join(sorted(bad))


def import_graph(modules: dict[str, Path], module_level_only: bool) -> dict[str, set[str]]:
    """module -> the package's modules it imports (all imports, or those run at import time)."""
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for target, top in imports_of(path):
            if module_level_only and not top:
                continue
            # `from pifhands.x import y`: y may be a module or a name in pifhands.x
            dest = target if target in modules else target.rpartition(".")[0]
            if dest in modules and dest != name:
                graph[name].add(dest)
    return graph


def mutual_pairs(graph: dict[str, set[str]]) -> list[tuple[str, str]]:
    """The pairs of modules that import each other, each pair once, sorted."""
    return sorted({(min(a, b), max(a, b)) for a, targets in graph.items() for b in targets if a in graph.get(b, ())})


def test_mutual_pairs_are_found_through_function_level_imports():
    graph = {"pifhands.a": {"pifhands.b"}, "pifhands.b": {"pifhands.a", "pifhands.c"}, "pifhands.c": set()}
    assert mutual_pairs(graph) == [("pifhands.a", "pifhands.b")]
    assert mutual_pairs({"pifhands.a": {"pifhands.b"}, "pifhands.b": set()}) == []


def test_imports_of_sees_function_level_imports(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("import os\nfrom pifhands.errors import UserError\n\n\n"
                 "def g():\n    from pifhands.synthetic import writer\n    return writer\n")
    assert imports_of(f) == [("pifhands.errors.UserError", True), ("pifhands.synthetic.writer", False)]


def test_no_two_modules_import_each_other():
    """Function-level imports count: a pair importing each other is one module in two files."""
    pairs = mutual_pairs(import_graph(all_modules(), module_level_only=False))
    assert not pairs, "modules that import each other:\n" + "\n".join(f"{a} <-> {b}" for a, b in pairs)


def test_no_module_level_import_cycle():
    graph = import_graph(all_modules(), module_level_only=True)
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                pytest.fail("module-level import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
