"""The layering of ARCHITECTURE.md: `shared` is the library the services and workers are
built on, so no module under `shared/` imports `services` or `workers` (at module level
or inside a function), and the services never import the workers' code nor the workers
the services'. The three folders install as one import package, `robomorph` (setup.py):
every import of the project's own code names it so, and nothing else is installed at
the top level."""

import ast
import os
import pathlib
import shutil
import subprocess
import sys
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
TOP = ("shared", "services", "workers")
# package -> the packages it must not import
FORBIDDEN = {
    "shared": {"services", "workers"},
    "services": {"workers"},
    "workers": {"services"},
}
SOURCES = ("shared", "services", "workers", "benchmarks", "tests", "scripts")


def imported(path: pathlib.Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def layer(module: str) -> str | None:
    """The project package (`shared`, `services`, `workers`) a module name is in."""
    parts = module.split(".")
    return parts[1] if parts[0] == "robomorph" and len(parts) > 1 else None


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_package_imports_a_layer_it_must_not(package):
    bad = {
        str(path.relative_to(ROOT)): sorted(up)
        for path in sorted((ROOT / package).rglob("*.py"))
        if (up := {m for m in imported(path) if layer(m) in FORBIDDEN[package]})
    }
    assert not bad, bad


def test_the_check_sees_an_upward_import(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from robomorph.services.app import create_app\n")
    assert layer(next(imported(module))) == "services"


def test_the_projects_code_is_imported_by_its_installed_name():
    bare = {
        str(path.relative_to(ROOT)): sorted(names)
        for folder in SOURCES
        for path in sorted((ROOT / folder).rglob("*.py"))
        if (names := {m for m in imported(path) if m.split(".")[0] in TOP})
    }
    assert not bare, bare


def test_the_wheel_installs_only_robomorph_at_the_top(tmp_path):
    # built from a copy: setuptools packs whatever an in-tree build/ folder holds
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md", "LICENSE", *TOP):
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy(ROOT / name, src / name)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(tmp_path), str(src)],
        check=True, capture_output=True,
    )  # fmt: skip
    (wheel,) = tmp_path.glob("robomorph-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names if ".dist-info/" not in n} == {"robomorph"}
    for top in TOP:
        assert f"robomorph/{top}/__init__.py" in names
    assert "robomorph/__init__.py" not in names  # a namespace package: no code of its own
    # the data files travel with their packages
    for data in ("services/static/", "shared/grammar/data/", "shared/evolution/prompts/",
                 "shared/db/migrations/versions/"):  # fmt: skip
        assert any(n.startswith(f"robomorph/{data}") for n in names), data
    assert "robomorph/shared/db/migrations/script.py.mako" in names

    # installed, not editable: the coordinator's start-up migration runs from the install
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    probe = (
        "import sys; from robomorph.shared.db import engine; "
        "assert engine.__file__.startswith(sys.argv[1]), engine.__file__; "
        "engine.migrate(engine.sqlite_url(sys.argv[2])); "
        "import sqlite3; print(sqlite3.connect(sys.argv[2]).execute("
        "'select version_num from alembic_version').fetchone()[0])"
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    done = subprocess.run(
        [sys.executable, "-c", probe, str(site), str(tmp_path / "installed.db")],
        cwd=tmp_path, env=env, capture_output=True, text=True,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    heads = sorted((ROOT / "shared/db/migrations/versions").glob("0*.py"))
    assert done.stdout.strip() == heads[-1].stem.split("_")[0], done.stdout
