"""scripts/check-imports: the first step of a device call finds the bundle's gaps."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# A finder that makes one module unimportable, as on a machine whose bundle lacks it.
BLOCK = """
import sys
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name == "tzlocal" or name.startswith("tzlocal."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
sys.meta_path.insert(0, _Block())
"""


def _check(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "scripts/check-imports", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_every_module_imports_here():
    r = _check()
    assert r.returncode == 0, r.stdout + r.stderr
    assert "modules imported" in r.stdout and "missing" not in r.stdout


def test_a_missing_dependency_is_named_with_who_needs_it(tmp_path):
    (tmp_path / "sitecustomize.py").write_text(BLOCK)
    import os

    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    r = _check("robomorph.workers", env=env)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "missing module 'tzlocal'" in r.stdout and "robomorph.workers.celery_app" in r.stdout
