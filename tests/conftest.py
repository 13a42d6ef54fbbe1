"""Shared test data: RoboGrammar's four published best designs (ROBOGRAMMAR.md §6), one
JAX persistent compilation cache for the whole test run, and the order scripts/test
hands test files to its workers in."""

import os
import shutil
import tempfile

import pytest

from robomorph.shared.compiler.render import choose_gl_backend

choose_gl_backend()  # as the CLI does: before anything imports mujoco (EGL when headless)

import robomorph.shared.sim  # noqa: E402,F401  (sets the CPU XLA flag MJX needs before JAX starts)

# One persistent compilation cache (robomorph.shared.sim.runtime) for every process of a test run:
# both pytest-xdist workers and the workers, evaluators and CLI runs the tests start as
# subprocesses, which inherit the variable. Most of the suite's time is XLA compiling, and
# `evaluate_xml` drops a design's programs from memory when it returns, so a program that
# several tests (or processes) run is compiled once per run and loaded after that. The
# directory is new each run (nothing from an earlier run or from ~/.cache is loaded), and
# a ROBOMORPH_JAX_CACHE set by the caller (a directory, or "off") wins. The tests of the
# cache itself give their subprocesses their own directories.
_JAX_CACHE_ENV = "ROBOMORPH_JAX_CACHE"
_jax_cache_key = pytest.StashKey[str]()


def pytest_configure(config):
    # the process that starts the run makes it: xdist's controller (its workers inherit
    # the variable) or the one process of a run without xdist; a worker has `workerinput`
    if hasattr(config, "workerinput") or os.environ.get(_JAX_CACHE_ENV):
        return
    path = tempfile.mkdtemp(prefix="robomorph-test-jax-cache-")
    os.environ[_JAX_CACHE_ENV] = path
    config.stash[_jax_cache_key] = path


def pytest_unconfigure(config):
    path = config.stash.get(_jax_cache_key, None)
    if path is not None:
        shutil.rmtree(path, ignore_errors=True)
        os.environ.pop(_JAX_CACHE_ENV, None)


# The longest test files, longest first (seconds in one process on a 2-core CPU, before
# the shared compilation cache). scripts/test hands files to its two xdist workers in this
# order (`--no-loadscope-reorder`), the rest after them as collected: xdist's own order
# (most tests first) left these few-test files for the end, where one worker went on with
# one of them for a minute or more after the other had run out of files.
LONG_FILES = (
    "tests/coordination/test_evaluator_process.py",  # 315 (its compile-ahead test 222)
    "tests/sim/test_batch_ahead.py",  # 230
    "tests/cli/test_cli.py",  # 228
    "tests/e2e/test_faults.py",  # 196
    "tests/sim/test_batched_sac.py",  # 117
    "tests/sim/test_controllers.py",  # 98, with test_keep_policy's SAC test since (70 s idle)
    "tests/benchmarks/test_gpu_design.py",  # 98
    "tests/e2e/test_service.py",  # 80
    "tests/sim/test_model_in_state.py",  # 79
    "tests/sim/test_env_contract.py",  # 58
    "tests/services/test_api.py",  # 31
    "tests/sim/test_mppi.py",  # 26
    "tests/report/test_report.py",  # 23
    "tests/sim/test_trajectory.py",  # 21
    "tests/sim/test_health.py",  # 21
)


def pytest_collection_modifyitems(config, items):
    rank = {path: i for i, path in enumerate(LONG_FILES)}
    # a stable sort: a file's tests stay together and in their order
    items.sort(key=lambda item: rank.get(item.nodeid.partition("::")[0], len(rank)))


# Redis databases of the local server (127.0.0.1:6379) the tests empty as they go: three
# for each pytest-xdist worker (scripts/test runs two), so that workers never share one.
REDIS_DBS_PER_WORKER = 3
REDIS_WORKERS = 4  # databases 3-14; 0-2 stay free for whatever else uses the server


def redis_url(which: int = 0) -> str:
    """This test process's Redis database number `which` (0, 1 or 2)."""
    import os

    assert 0 <= which < REDIS_DBS_PER_WORKER
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").removeprefix("gw") or 0)
    if worker >= REDIS_WORKERS:
        raise pytest.UsageError(
            f"at most {REDIS_WORKERS} pytest-xdist workers share the local Redis (asked for "
            f"worker {worker}); run with -n {REDIS_WORKERS} or fewer"
        )
    db = 14 - which - REDIS_DBS_PER_WORKER * worker
    return f"redis://127.0.0.1:6379/{db}"


ROBOGRAMMAR_DESIGNS = {
    "ridged": [
        0,
        7,
        1,
        13,
        1,
        2,
        16,
        12,
        13,
        6,
        4,
        19,
        4,
        17,
        5,
        3,
        2,
        16,
        4,
        5,
        18,
        9,
        8,
        9,
        9,
        8,
    ],
    "flat": [
        0,
        12,
        7,
        1,
        12,
        3,
        10,
        1,
        3,
        1,
        12,
        12,
        1,
        3,
        10,
        2,
        16,
        8,
        1,
        3,
        12,
        4,
        1,
        3,
        2,
        12,
        18,
        9,
        18,
        8,
        5,
        5,
        1,
        12,
        6,
        3,
    ],
    "gap": [
        0,
        1,
        1,
        7,
        1,
        6,
        10,
        3,
        2,
        4,
        10,
        10,
        3,
        16,
        4,
        16,
        18,
        2,
        5,
        16,
        8,
        4,
        8,
        8,
        18,
        4,
        5,
        15,
        9,
        8,
        8,
    ],
    "frozen": [0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8],
}


@pytest.fixture(scope="session")
def grammar():
    from robomorph.shared.grammar import load_grammar

    return load_grammar()
