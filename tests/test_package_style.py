"""Every package `__init__.py` is written one way (docs/ARCHITECTURE.md, "The tree"): a docstring, and
where the package has a public face a `_PUBLIC` table (name -> defining module) with
`__all__ = sorted(_PUBLIC)` and `__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())`,
so that importing a package imports nothing else."""
from __future__ import annotations

import ast
import importlib
import inspect
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pifhands"
#: the only imports a package `__init__.py` holds
ALLOWED_IMPORTS = {("__future__", "annotations"), ("pifhands._util.lazy", "lazy_names")}
#: packages whose import has a purpose of its own, and why
SIDE_EFFECTS = {
    "pifhands.datasets.readers": "importing the readers registers their formats (pifhands.datasets.formats)",
}
#: names besides the table's in a package's `__all__`
EXTRA_ALL = {"pifhands": ["__version__"]}


def package_files() -> list[Path]:
    return sorted(PACKAGE.rglob("__init__.py"))


def package_name(path: Path) -> str:
    return ".".join(path.parent.relative_to(ROOT).parts)


PACKAGES = [pytest.param(p, id=package_name(p)) for p in package_files()]


@pytest.mark.parametrize("path", PACKAGES)
def test_the_package_says_what_is_inside(path):
    assert (ast.get_docstring(ast.parse(path.read_text())) or "").strip(), f"{path}: no docstring"


@pytest.mark.parametrize("path", PACKAGES)
def test_the_package_imports_only_the_lazy_helper(path):
    if package_name(path) in SIDE_EFFECTS:
        pytest.skip(SIDE_EFFECTS[package_name(path)])
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {(a.name, "") for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            found |= {(node.module or "", a.name) for a in node.names}
    assert found <= ALLOWED_IMPORTS, f"{path}: imports {sorted(found - ALLOWED_IMPORTS)}"


@pytest.mark.parametrize("path", PACKAGES)
def test_the_package_defines_no_code(path):
    """Functions and classes live in the package's modules, the `__init__.py` only names them."""
    tree = ast.parse(path.read_text())
    defined = [n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))]
    assert not defined, f"{path}: defines {defined}; move them into a module and list them in _PUBLIC"


@pytest.mark.parametrize("path", PACKAGES)
def test_the_public_names_resolve_lazily_to_their_modules(path):
    name = package_name(path)
    source = path.read_text()
    pkg = importlib.import_module(name)
    table = pkg.__dict__.get("_PUBLIC")
    if table is None:
        assert "__all__" not in source and "__getattr__" not in source, f"{path}: a public face without _PUBLIC"
        return
    assert "__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())" in source, path
    assert pkg.__all__ == sorted(table) + EXTRA_ALL.get(name, []), f"{name}: __all__ != sorted(_PUBLIC)"
    listed = dir(pkg)
    for public, module in table.items():
        value = getattr(pkg, public)
        assert getattr(importlib.import_module(module), public) is value, f"{name}.{public} is not {module}'s"
        if name != "pifhands" and (inspect.isclass(value) or inspect.isfunction(value)):
            assert value.__module__ == module, f"{name}.{public} is defined in {value.__module__}, not {module}"
        assert public in listed, f"dir({name}) does not list {public}"


@pytest.mark.parametrize("path", PACKAGES)
def test_no_public_name_is_also_a_submodule(path):
    """A public name that is also a submodule's name would turn into the module once that is imported
    (Python sets the package attribute), so which object a user gets would depend on import order."""
    name = package_name(path)
    table = importlib.import_module(name).__dict__.get("_PUBLIC") or {}
    submodules = {p.stem for p in path.parent.glob("*.py") if p.stem != "__init__"}
    submodules |= {p.name for p in path.parent.iterdir() if (p / "__init__.py").is_file()}
    clashes = sorted(set(table) & submodules)
    assert not clashes, f"{name}: public names {clashes} are also submodules"
