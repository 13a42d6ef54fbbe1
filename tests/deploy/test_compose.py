"""docker-compose.yml, validated without a Docker engine: Debian's docker-compose parses
and resolves it (`config`), and the resolved services have what operations rely on.
The commands the services run are tested directly elsewhere (tests/e2e)."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
SECRETS = {
    "POSTGRES_PASSWORD": "pw",
    "ROBOMORPH_API_TOKEN": "a" * 20,
    "ROBOMORPH_WORKER_TOKEN": "b" * 20,
    "FLOWER_PASSWORD": "f",
}


def compose_config(env: dict[str, str]) -> subprocess.CompletedProcess:
    exe = shutil.which("docker-compose")
    assert exe, "docker-compose (Debian package docker-compose) is needed; scripts/test installs it"
    clean = {k: v for k, v in os.environ.items() if k not in SECRETS}
    return subprocess.run(
        [exe, "-f", str(ROOT / "docker-compose.yml"), "config"], env={**clean, **env},
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip


@pytest.fixture(scope="module")
def resolved():
    proc = compose_config(SECRETS)
    assert proc.returncode == 0, proc.stderr
    return yaml.safe_load(proc.stdout)


def test_secrets_have_no_working_defaults():
    for missing in SECRETS:
        env = {k: v for k, v in SECRETS.items() if k != missing}
        proc = compose_config(env)
        assert proc.returncode != 0 and missing in proc.stderr


def test_services_and_their_order(resolved):
    services = resolved["services"]
    assert {"postgres", "redis", "migrate", "api", "generate", "gpu0", "gpu1", "flower"} <= set(
        services
    )
    assert services["api"]["depends_on"]["migrate"]["condition"] == "service_completed_successfully"
    assert services["migrate"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    for name in ("postgres", "redis", "api"):
        assert "healthcheck" in services[name]
    assert "--appendonly" in services["redis"]["command"]


def test_one_gpu_worker_per_gpu(resolved):
    services = resolved["services"]
    gpus = {n: s for n, s in services.items() if n.startswith("gpu")}
    ids = []
    for name, svc in gpus.items():
        (device,) = svc["deploy"]["resources"]["reservations"]["devices"]
        assert device["capabilities"] == ["gpu"] and "count" not in device
        ids += device["device_ids"]
        cmd = svc["command"]
        assert cmd[:3] == ["robomorph", "worker", "gpu"] and cmd[cmd.index("--name") + 1] == name
        assert svc["init"] is True and svc["environment"]["ROBOMORPH_ENV"] == "production"
        # the compilation cache the evaluator uses (robomorph.shared.sim.runtime) is the shared volume
        cache = svc["environment"]["ROBOMORPH_JAX_CACHE"]
        targets = [v["target"] if isinstance(v, dict) else v.split(":")[1] for v in svc["volumes"]]
        assert cache in targets
    assert sorted(ids) == ["0", "1"]


def test_llm_keys_go_to_the_generate_worker_only_and_endpoints_to_both_sides(resolved):
    services = resolved["services"]
    holders = {
        n for n, svc in services.items() if "OPENAI_API_KEY" in (svc.get("environment") or {})
    }
    assert holders == {"generate"}
    # the API refuses and the worker re-checks against the same table
    for name in ("api", "generate"):
        env = services[name]["environment"]
        assert "ROBOMORPH_LLM_ENDPOINTS" in env and "OPENAI_BASE_URL" in env
    assert "ROBOMORPH_READ_TOKEN" in services["api"]["environment"]
    assert "ROBOMORPH_READ_TOKEN" not in services["gpu0"]["environment"]
