"""The package's layout obeys docs/ARCHITECTURE.md: each sub-package imports only what its row in
the dependency table allows (function-level imports included), and no module-level import cycle."""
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


def test_no_module_level_import_cycle():
    modules = all_modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for target, top in imports_of(path):
            if not top:
                continue
            # `from pifhands.x import y`: y may be a module or a name in pifhands.x
            dest = target if target in modules else target.rpartition(".")[0]
            if dest in modules and dest != name:
                graph[name].add(dest)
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
