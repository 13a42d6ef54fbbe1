"""The layering of ARCHITECTURE.md: `shared` is the library the services and workers are
built on, so no module under `shared/` imports `services` or `workers` (at module level
or inside a function), and the services never import the workers' code nor the workers
the services'."""

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
# package -> the top-level packages it must not import
FORBIDDEN = {
    "shared": {"services", "workers"},
    "services": {"workers"},
    "workers": {"services"},
}


def imported(path: pathlib.Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_package_imports_a_layer_it_must_not(package):
    bad = {
        str(path.relative_to(ROOT)): sorted(up)
        for path in sorted((ROOT / package).rglob("*.py"))
        if (up := {m for m in imported(path) if m.split(".")[0] in FORBIDDEN[package]})
    }
    assert not bad, bad


def test_the_check_sees_an_upward_import(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from services.app import create_app\n")
    assert "services.app" in set(imported(module))
