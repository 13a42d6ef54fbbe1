"""The GPU benchmark's batch mode, run as on the device but on the CPU with MPPI (no JAX
compile): jobs go through real warm evaluator processes, results and throughput are
written, and --resume runs only what is missing."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from tests.conftest import redis_url

ROOT = Path(__file__).resolve().parents[2]


def _bench(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "benchmarks/gpu_design.py", "--panel", "--controller", "mppi",
           "--presets", "smoke", "--slots", "2", *args]  # fmt: skip
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_batch_through_evaluator_slots_then_resume(tmp_path):
    out = tmp_path / "bench.json"
    first = _bench("--designs", "sampled-1", "--out", str(out))
    assert first.returncode == 0, first.stderr[-2000:]
    report = json.loads(out.read_text())
    assert report["device"] == "cpu" and report["designs"] == ["sampled-1"]
    [row] = report["results"]
    assert row["status"] == "ok" and row["fitness"] is not None and row["slot"] in (0, 1)
    lengths = row["lengths"]  # how long the fitness rollouts lasted, beside the fitness
    assert lengths["rollouts"] == 1 and lengths["episode_length"] > 0
    assert 0 < lengths["median_length"] <= lengths["episode_length"] and lengths["full_length"] in (
        0,
        1,
    )
    assert report["batch"]["jobs"] == 1 and report["batch"]["gpu_s_per_design"] > 0
    assert report["host"]["cpus"] >= 1 and report["batch"]["host"] == report["host"]

    out2 = tmp_path / "bench2.json"
    again = _bench("--designs", "sampled-1,sampled-5", "--out", str(out2), "--resume", str(out))
    assert again.returncode == 0, again.stderr[-2000:]
    report = json.loads(out2.read_text())
    assert [r["design"] for r in report["results"]] == ["sampled-1", "sampled-5"]
    assert report["results"][0] == row  # kept, not run again
    assert [c["jobs"] for c in report["calls"]] == [1, 1]
    assert report["batch_total"]["jobs"] == 2


def test_deadline_leaves_the_rest_for_a_resume_call(tmp_path):
    out = tmp_path / "bench.json"
    first = _bench("--designs", "sampled-1,sampled-5", "--slots", "1", "--deadline", "1",
                   "--out", str(out))  # fmt: skip
    assert first.returncode == 0, first.stderr[-2000:]
    report = json.loads(out.read_text())
    assert [r["design"] for r in report["results"]] == ["sampled-1"]
    assert report["batch"]["jobs"] == 1 and report["batch"]["left"] == 1

    out2 = tmp_path / "bench2.json"
    again = _bench("--designs", "sampled-1,sampled-5", "--slots", "1", "--out", str(out2),
                   "--resume", str(out))  # fmt: skip
    assert again.returncode == 0, again.stderr[-2000:]
    report = json.loads(out2.read_text())
    assert [r["design"] for r in report["results"]] == ["sampled-1", "sampled-5"]
    assert report["batch"]["left"] == 0 and report["batch_total"]["jobs"] == 2


def test_a_call_killed_at_its_limit_still_counts_its_time(tmp_path):
    """`timeout` ends a device call with SIGTERM: the finished jobs and the call's card time
    stay in the file, marked cut, and a --resume call counts that time in the total."""
    out = tmp_path / "bench.json"
    cmd = [sys.executable, "benchmarks/gpu_design.py", "--panel", "--controller", "mppi",
           "--presets", "smoke", "--slots", "1", "--designs", "sampled-1,sampled-5,sampled-7",
           "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and len(json.loads(out.read_text() or "{}").get("results", [])) == 1:
                break
            time.sleep(0.2)
        assert proc.poll() is None, proc.stdout.read()[-2000:]
        proc.send_signal(signal.SIGTERM)
        log = proc.communicate(timeout=60)[0]
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, log[-2000:]
    assert "recorded as cut" in log
    report = json.loads(out.read_text())
    [call] = report["calls"]
    assert call["cut"] is True and call["jobs"] == 1 and call["left"] == 2 and call["slots"] == 1
    first_wall = call["wall_s"]
    assert first_wall >= report["results"][0]["finished_at_s"]  # counted to the signal

    out2 = tmp_path / "bench2.json"
    again = _bench("--designs", "sampled-1,sampled-5,sampled-7", "--slots", "1", "--out", str(out2),
                   "--resume", str(out))  # fmt: skip
    assert again.returncode == 0, again.stderr[-2000:]
    report = json.loads(out2.read_text())
    assert [c["cut"] for c in report["calls"]] == [True, False]
    total = report["batch_total"]
    assert total["jobs"] == 3 and total["cut_calls"] == 1
    assert total["wall_s"] == round(first_wall + report["calls"][1]["wall_s"], 1)


def test_resume_refuses_a_file_made_with_other_settings(tmp_path):
    out = tmp_path / "bench.json"
    out.write_text(json.dumps({"presets": ["paper"], "variants": [{}], "results": []}))
    r = _bench("--designs", "sampled-1", "--resume", str(out))
    assert r.returncode != 0 and "other presets or variants" in r.stderr

    # a slot sweep keeps one file per slot count: a pass of 2 slots cannot continue one of 4
    calls = [{"slots": 4, "jobs": 1, "wall_s": 1.0}]
    out.write_text(
        json.dumps({"presets": ["smoke"], "variants": [{}], "results": [], "calls": calls})
    )
    r = _bench("--designs", "sampled-1", "--resume", str(out))
    assert r.returncode != 0 and "--slots [4]" in r.stderr


def test_also_adds_repeat_trainings_after_the_panel_jobs(tmp_path):
    out = tmp_path / "bench.json"
    r = _bench("--designs", "sampled-1", "--slots", "1", "--also", "sampled-5:3",
               "--also", "sampled-1:0", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads(out.read_text())
    # sampled-1 seed 0 is a panel job already: it runs once, the extra one after it
    assert [(x["design"], x["seed"]) for x in report["results"]] == [
        ("sampled-1", 0),
        ("sampled-5", 3),
    ]
    assert report["batch"]["jobs"] == 2


def test_also_names_what_it_wants():
    r = _bench("--also", "sampled-1")
    assert r.returncode != 0 and "NAME:SEED" in r.stderr and "sampled-1" in r.stderr


def test_unknown_design_names_the_valid_ones():
    r = _bench("--designs", "robogrammar-moon")
    assert r.returncode != 0 and "robogrammar-flat" in r.stderr


def test_generation_benchmark_through_the_service(tmp_path):
    """benchmarks/generation.py: one generation through coordinator, generate worker and
    1 then 2 GPU workers (CPU, synthetic evaluator), with the work spread over both."""
    import shutil

    redis_args = ["--redis-url", redis_url(0)]
    if shutil.which("redis-server"):  # the way it runs on the device: a server of its own
        redis_args = ["--redis-server", shutil.which("redis-server")]
    out = tmp_path / "gen.json"
    cmd = [sys.executable, "benchmarks/generation.py", "--gpus", "1,2", "--slots", "2",
           "--population", "8", "--evaluator", "synthetic", "--synthetic-seconds", "0.5",
           "--controller", "mppi", "--preset", "smoke", "--out", str(out), "--logs", str(tmp_path / "logs.tar.gz"),
           *redis_args]  # fmt: skip
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    report = json.loads(out.read_text())
    assert report["command"].startswith("python benchmarks/generation.py --gpus 1,2 --slots 2")
    assert report["date"].startswith("20") and report["date"].endswith("+00:00")
    rows = report["rows"]
    assert [(row["gpus"], row["status"]) for row in rows] == [(1, "completed"), (2, "completed")]
    one, two = rows
    assert one["evaluations"] == two["evaluations"] > 0  # same designs for both counts
    assert one["scaling_efficiency"] == 1.0 and two["scaling_efficiency"] > 0
    assert set(two["workers"]) == {"gpu0", "gpu1"}  # both cards got work
    assert all(w["evaluations"] > 0 for w in two["workers"].values())
    assert two["load_balance"] is not None and 0 < two["load_balance"] <= 1
    import tarfile

    with tarfile.open(tmp_path / "logs.tar.gz") as logs:
        names = logs.getnames()
    assert "g2-s2/gpu1.log" in names and "g1-s2/coordinator.log" in names


def test_generation_benchmark_runs_a_short_evolution(tmp_path):
    """--generations: several generations through the service, each one's figures and
    every design kept; --sim-overrides reaches the run; the worker flags are passed on and
    recorded (no nvidia-smi here: no utilisation samples)."""
    out = tmp_path / "evo.json"
    cmd = [sys.executable, "benchmarks/generation.py", "--gpus", "1", "--slots", "2",
           "--batch", "2", "--compile-ahead",
           "--population", "4", "--generations", "3", "--evaluator", "synthetic",
           "--sim-overrides", '{"synthetic_seconds": 0.3}',
           "--controller", "mppi", "--preset", "smoke", "--out", str(out),
           "--redis-url", redis_url(1)]  # fmt: skip
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    [row] = json.loads(out.read_text())["rows"]
    assert row["status"] == "completed" and row["designs"] == 12
    gens = row["generations"]
    assert [g["number"] for g in gens] == [1, 2, 3]
    assert all(g["status"] == "done" and g["wall_s"] is not None for g in gens)
    best = [g["best_fitness"] for g in gens]
    assert all(b is not None for b in best) and best == sorted(best)  # Q's best never falls
    designs = row["design_list"]
    assert len(designs) == 12 and all(d["text"] for d in designs)
    assert max(d["fitness"] for d in designs if d["fitness"] is not None) == row["best_fitness"]
    evaluated = [d for d in designs if d["status"] == "evaluated" and d["reused_from"] is None]
    assert len(evaluated) == row["evaluations"]
    assert all(d["worker"] == "gpu0" and d["slot_s"] >= 0.3 for d in evaluated)  # the override ran
    assert all(d["lengths"] is None for d in evaluated)  # the synthetic evaluator runs no rollouts
    assert row["worker_options"] == ["--batch", "2", "--compile-ahead"]
    assert row["gpu_utilization"] is None


def test_design_lengths_read_from_a_stored_run(tmp_path):
    """The `paper` evolution's stored results (benchmarks/results/2026-12-13-evolution-paper-flat-seed0-h200.db): its best
    fitness, 0.546 m/s, came from a policy that falls forward within ~14 control steps in
    most rollouts; generation 3's 0.254 ran every rollout to the end."""
    import shutil

    from benchmarks.generation import design_lengths

    db = tmp_path / "run.db"
    shutil.copy(ROOT / "benchmarks/results/2026-12-13-evolution-paper-flat-seed0-h200.db", db)
    run_id = json.loads(
        (
            ROOT / "benchmarks/results/2026-12-13-evolution-paper-flat-seed0-ledger-h200.json"
        ).read_text()
    )["run_id"]
    lengths = design_lengths(f"sqlite:///{db}", run_id)
    assert len(lengths) == 28  # every evaluation that ran (reused designs have none of their own)
    import sqlite3

    with sqlite3.connect(db) as c:
        ranked = [row for (row,) in c.execute(
            "SELECT design_row FROM evaluations WHERE status = 'done' ORDER BY fitness DESC")]  # fmt: skip
    best, second = lengths[ranked[0]], lengths[ranked[1]]
    assert best == {
        "rollouts": 128,
        "full_length": 7,
        "median_length": 14.0,
        "episode_length": 1000,
    }
    assert second["full_length"] == 128  # 0.254 m/s for the whole 20 s


def test_generation_benchmark_continues_a_drained_run_in_a_later_call(tmp_path):
    """--state and --drain-at: the first call drains its GPU worker part-way (the running
    evaluations finish, nothing new is taken) and leaves the run in the state folder; a
    second call with the same arguments continues that run, not a new one, to the end.
    Every design is evaluated once over the two calls, and the calls' counts add up."""
    state = tmp_path / "state"
    cmd = [sys.executable, "benchmarks/generation.py", "--gpus", "1", "--slots", "2",
           "--population", "4", "--generations", "3", "--evaluator", "synthetic",
           "--synthetic-seconds", "3", "--controller", "mppi", "--preset", "smoke",
           "--redis-url", redis_url(2), "--state", str(state)]  # fmt: skip
    first = subprocess.run([*cmd, "--drain-at", "6", "--out", str(tmp_path / "1.json")],
                           cwd=ROOT, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert first.returncode == 0, first.stdout[-2000:] + first.stderr[-2000:]
    [one] = json.loads((tmp_path / "1.json").read_text())["rows"]
    assert one["status"] == "running"  # stopped part-way, by the drain
    [call] = one["calls"]
    assert call["drained"]["not_exited"] == []  # the worker finished what it ran and left
    assert 0 < call["finished"] < 12
    assert (
        call["cards"] == [] and call["host"]["cpus"] > 0
    )  # which machine each call ran on (no cards here)
    assert (state / "run.db").exists() and json.loads((state / "run.json").read_text())[
        "run_id"
    ] == one["run_id"]

    other = subprocess.run([*cmd[:-2], "--state", str(state), "--population", "5"], cwd=ROOT,
                           capture_output=True, text=True, timeout=600)  # fmt: skip
    assert other.returncode != 0 and "holds a run made with other arguments" in other.stderr

    second = subprocess.run([*cmd, "--out", str(tmp_path / "2.json")],
                            cwd=ROOT, capture_output=True, text=True, timeout=600)  # fmt: skip
    assert second.returncode == 0, second.stdout[-2000:] + second.stderr[-2000:]
    [two] = json.loads((tmp_path / "2.json").read_text())["rows"]
    assert two["status"] == "completed" and two["run_id"] == one["run_id"]
    assert [g["number"] for g in two["generations"]] == [1, 2, 3]
    assert len(two["calls"]) == 2 and two["calls"][0] == call
    evaluated = [
        d for d in two["design_list"] if d["status"] == "evaluated" and d["reused_from"] is None
    ]
    assert len(two["design_list"]) == 12
    assert sum(c["finished"] for c in two["calls"]) == len(evaluated) == two["evaluations"]
    assert two["gpu_s_per_design"] > 0


def test_designs_file_runs_our_own_best_designs(tmp_path):
    out = tmp_path / "bench.json"
    r = _bench("--designs-file", "benchmarks/evolved.json", "--designs", "evolved-mpc-flat",
               "--slots", "1", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads(out.read_text())
    [row] = report["results"]
    assert row["design"] == "evolved-mpc-flat" and row["status"] == "ok"
    assert report["designs_file"] == "benchmarks/evolved.json"

    r = _bench("--designs-file", "benchmarks/evolved.json", "--designs", "sampled-1")
    assert (
        r.returncode != 0 and "unknown panel design" in r.stderr and "evolved-mpc-flat" in r.stderr
    )

    bad = tmp_path / "designs.json"
    for text in ("not json", '{"designs": [{"name": "x"}]}'):
        bad.write_text(text)
        r = _bench("--designs-file", str(bad))
        assert (
            r.returncode != 0
            and f"--designs-file {bad}:" in r.stderr
            and "Traceback" not in r.stderr
        )
    r = _bench("--designs-file", str(tmp_path / "missing.json"))
    assert r.returncode != 0 and "FileNotFoundError" in r.stderr and "Traceback" not in r.stderr


def test_calls_total_counts_each_calls_gpus_and_the_row_says_nothing_of_falls_without_an_episode(
    capsys,
):
    sys.path.insert(0, str(ROOT))
    from benchmarks.gpu_design import _print_row, calls_total

    total = calls_total(
        [
            {"jobs": 4, "wall_s": 100.0, "gpus": 1},
            {"jobs": 4, "wall_s": 50.0, "gpus": 2, "cut": True},
        ]
    )
    assert (
        total["card_s"] == 200.0 and total["gpu_s_per_design"] == 25.0 and total["cut_calls"] == 1
    )
    assert total["designs_per_hour"] == round(3600 * 8 / 150, 1)

    row = {"design": "d", "preset": "paper", "variant": 0, "seed": 0, "status": "ok", "fitness": 0.1,
           "spread": 0.0, "compile_s": 1.0, "train_s": 2.0, "eval_s": 1.0, "total_s": 3.0}  # fmt: skip
    _print_row({**row, "lengths": {"rollouts": 8, "full_length": None, "median_length": 40}})
    _print_row({**row, "lengths": {"rollouts": 8, "full_length": 3, "median_length": 40}})
    first, second = capsys.readouterr().out.splitlines()
    assert "(8 rollouts, median 40 steps)" in first and "None" not in first
    assert "(3/8 rollouts to the end, median 40 steps)" in second


def test_deterministic_is_recorded_and_a_resume_keeps_to_it(tmp_path):
    """`--deterministic` reaches the evaluator processes (results record it among their
    versions) and a resume call may not mix repeatable trainings with others."""
    out = tmp_path / "bench.json"
    r = _bench("--designs", "sampled-1", "--deterministic", "--out", str(out))
    assert r.returncode == 0, r.stderr[-2000:]
    report = json.loads(out.read_text())
    assert "--xla_gpu_deterministic_ops=true" in report["versions"]["xla_flags"].split()
    r = _bench("--designs", "sampled-1,sampled-5", "--resume", str(out))
    assert r.returncode != 0
    assert "ran with deterministic GPU ops, this call without" in r.stderr


def test_deterministic_refuses_xla_flags_that_say_otherwise():
    env = {**os.environ, "XLA_FLAGS": "--xla_gpu_deterministic_ops=false"}
    cmd = [sys.executable, "benchmarks/generation.py", "--deterministic"]
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode != 0 and r.stderr.startswith("--deterministic: deterministic GPU ops")
