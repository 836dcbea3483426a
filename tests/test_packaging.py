"""The wheel is complete: built, installed into a fresh virtual environment (not editable) and run
from another folder, it finds its recipes and trains."""
from __future__ import annotations

import shutil
import site
import subprocess
import sys
import tomllib
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_sub_package():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    tree = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "pifhands").rglob("__init__.py")}
    assert listed == tree | {"pifhands.configs"}, (sorted(tree - listed), sorted(listed - tree))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from a copy of the sources (a build/ folder left in the checkout would
    otherwise put modules that no longer exist into it)."""
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("wheel")
    junk = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    for name in ("pifhands", "configs"):
        shutil.copytree(ROOT / name, src / name, ignore=junk)
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    build = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w", str(out)]
    # the environment's own setuptools first (offline); a fresh virtualenv's may be too old to build
    # wheels (setuptools < 70.1 without the `wheel` package), then pip's isolated build, as `pip install` does
    done = subprocess.run([*build, "--no-build-isolation"], capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        done = subprocess.run(build, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    (path,) = out.glob("pifhands-*.whl")
    return path


def test_wheel_ships_the_recipes(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    recipes = {p.name for p in (ROOT / "configs").glob("*.json")}
    assert recipes and {f"pifhands/configs/{r}" for r in recipes} <= names
    assert not any(n.startswith(("tests/", "benchmarks/")) for n in names)
    modules = {n for n in names if n.startswith("pifhands/") and n.endswith(".py")}
    assert modules == {str(p.relative_to(ROOT)) for p in (ROOT / "pifhands").rglob("*.py")}


def _see_running_site_packages(python: Path) -> None:
    """Give the environment at `python` the dependencies of the interpreter running the tests:
    a .pth file in its own site-packages lists the running interpreter's site-packages (those of
    a virtualenv when the tests run in one; `system_site_packages` would give the base
    interpreter's instead). The listed folders are appended after the environment's own, and their
    .pth files are not read, so an editable install of pifhands there stays out of sight."""
    own = subprocess.run([str(python), "-c", "import site; print(site.getsitepackages()[0])"],
                         check=True, capture_output=True, text=True).stdout.strip()
    folders = [*site.getsitepackages(), site.getusersitepackages()]
    folders = [f for f in dict.fromkeys(folders) if Path(f).is_dir() and Path(f) != Path(own)]
    (Path(own) / "_running_site_packages.pth").write_text("".join(f + "\n" for f in folders))


def test_installed_wheel_trains_from_another_folder(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    _see_running_site_packages(python)
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
                   check=True, capture_output=True, timeout=300)
    work = tmp_path / "elsewhere"
    work.mkdir()
    where = subprocess.run([str(python), "-c", "import pifhands; print(pifhands.__file__)"], cwd=work,
                           check=True, capture_output=True, text=True).stdout.strip()
    assert str(env_dir) in where and str(ROOT) not in where, where
    run = subprocess.run([str(env_dir / "bin" / "pifhands"), "train", "--model", "hand", "--dataset", "synthetic",
                          "--backbone", "compact-tiny", "--train-images", "8", "--val-images", "2",
                          "--crop-size", "65", "--batch-size", "2", "--epochs", "1", "--workers", "0",
                          "--threads", "1", "--no-progress", "--out", "run", "--set", "data.cache_dir=cache"],
                         cwd=work, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-3000:]
    assert (work / "run" / "last.pt").is_file()
