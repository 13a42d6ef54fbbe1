"""The real `robomorph` entry point, as a user runs it (a subprocess, tiny budgets)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FROZEN = "0, 1, 1, 1, 6, 7, 10, 11, 13, 2, 4, 3, 4, 16, 8, 14, 4, 8, 3, 15, 15, 5, 3, 9, 8"


def robomorph(
    *args: str, stdin: bytes | None = None, env: dict | None = None, timeout: float = 300
):
    import os

    full_env = {k: v for k, v in os.environ.items() if k != "OPENAI_API_KEY"}
    full_env.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "robomorph.shared.cli", *args], cwd=ROOT, input=stdin, capture_output=True,
        timeout=timeout, env=full_env,
    )  # fmt: skip


def test_design_tools_round_trip(tmp_path):
    out = robomorph("design", "convert", "--rules", FROZEN)
    assert out.returncode == 0, out.stderr
    design = tmp_path / "frozen.design"
    design.write_bytes(out.stdout)
    check = robomorph("design", "check", str(design))
    assert check.returncode == 0 and check.stdout.startswith(b"ok d")
    back = robomorph("design", "convert", "-", stdin=out.stdout)
    assert back.stdout.decode().strip() == FROZEN
    xml = tmp_path / "robot.xml"
    comp = robomorph(
        "design", "compile", str(design), "--terrain", "ridged", "--self-collisions", "-o", str(xml)
    )
    assert comp.returncode == 0 and xml.read_text().startswith("<mujoco")
    png = tmp_path / "robot.png"
    show = robomorph("design", "show", str(design), "--terrain", "frozen", "-o", str(png))
    assert show.returncode == 0, show.stderr
    assert png.read_bytes().startswith(b"\x89PNG")
    sample = robomorph("design", "sample", "--seed", "3", "--count", "2", "--rules")
    assert sample.returncode == 0 and sample.stdout.count(b"# design d") == 2


@pytest.mark.parametrize(
    "args,stdin,needle",
    [
        (("design", "check", "-"), b"1. make_robt robot\n", b"unknown_rule"),
        (("design", "check", "-"), b"", b"empty_design"),
        (("design", "check", "-"), b"\xff\xfe\x00", b"not_utf8"),
        (("design", "check", "/no/such/file"), None, b"not_found"),
        (("design", "convert", "--rules", "0, 99"), None, b"out of range"),
        (("design", "compile", "-", "--terrain", "moon"), FROZEN.encode(), b"error"),
        (("evaluate", "--rules", "0, 7", "--controller", "mppi"), None, b"incomplete_derivation"),
        (
            ("evaluate", "--rules", FROZEN, "--fitness", "distance"),
            None,
            b"'distance' is not one of",
        ),
        (("run", "--fitness", "distance", "--generations", "1"), None, b"'distance' is not one of"),
        (("run", "--terrain", "moon", "--generations", "1"), None, b"'moon' is not one of"),
        (("run", "--no-such-option"), None, b"No such option"),
        (("evaluate", "--rules", FROZEN, "--sim", "mppi.episods=2"), None, b"mppi.episods"),
        (("evaluate", "--rules", FROZEN, "--sim", "mppi.episodes"), None, b"KEY=VALUE"),
        (("run", "--sim", "mppi.episodes=0", "--generations", "1"), None, b"bad_sim_settings"),
        (("run", "--sim", "fitness_per=episode", "--generations", "1"), None, b"--fitness"),
        (("run", "--sim", 'terrain_scan=[0, "a"]', "--generations", "1"), None, b"list of numbers"),
        (("run", "--sim", "terrain_scan=[0, 9]", "--generations", "1"), None, b"within"),
    ],
)
def test_bad_input_is_one_line_and_non_zero(args, stdin, needle):
    out = robomorph(*args, stdin=stdin)
    assert out.returncode != 0
    assert needle in out.stderr
    assert b"Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_compile_of_an_unknown_terrain_names_the_valid_ones(tmp_path):
    design = tmp_path / "d"
    design.write_bytes(robomorph("design", "convert", "--rules", FROZEN).stdout)
    out = robomorph("design", "compile", str(design), "--terrain", "moon")
    assert out.returncode != 0 and b"unknown_terrain" in out.stderr and b"ridged" in out.stderr


def test_prompt_prints_the_generation_one_prompt():
    out = robomorph("prompt", "--terrain", "flat", "--seed", "0")
    text = out.stdout.decode()
    assert out.returncode == 0
    assert "Your task is to design a single robot." in text and "make_body_with_legs" in text


def test_evaluate_prints_fitness_with_spread(tmp_path):
    result = tmp_path / "r.json"
    out = robomorph("evaluate", "--rules", FROZEN, "--terrain", "flat", "--controller", "mppi",
                    "--preset", "smoke", "--json", str(result))  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert b"fitness" in out.stdout and b"\xc2\xb1" in out.stdout  # the ± spread
    data = json.loads(result.read_text())
    assert data["status"] == "ok" and data["timings"]["total_s"] > 0
    assert data["config"]["fitness_per"] == "rollout"  # eq. 2 as the paper has it, unless asked
    lengths = data["rollouts"]["lengths"]  # and how long the rollouts lasted, from the result
    full = sum(n >= data["config"]["episode_length"] for n in lengths)
    assert f"{full} of {len(lengths)} rollouts ran the whole episode".encode() in out.stdout
    assert (b"note: most of its rollouts ended early" in out.stdout) is (2 * full < len(lengths))


def test_evaluate_over_several_seeds_gives_each_and_their_summary(tmp_path):
    """--seeds N evaluates seed, seed+1, ...: each is the result that --seed alone gives,
    and the summary is their mean, spread and t interval."""
    args = ("evaluate", "--rules", FROZEN, "--controller", "mppi", "--preset", "smoke",
            "--sim", "episode_length=60")  # fmt: skip
    many, one = tmp_path / "many.json", tmp_path / "one.json"
    out = robomorph(*args, "--seed", "2", "--seeds", "3", "--json", str(many))
    assert out.returncode == 0, out.stderr
    assert robomorph(*args, "--seed", "3", "--json", str(one)).returncode == 0
    data = json.loads(many.read_text())
    assert data["seeds"] == [2, 3, 4] and [r["seeds"] for r in data["results"]]
    assert data["results"][1]["fitness"] == json.loads(one.read_text())["fitness"]
    values = [r["fitness"] for r in data["results"]]
    assert len(set(values)) == 3  # three draws, not one repeated
    summary = data["summary"]
    import statistics

    assert summary["n"] == 3 and summary["failed"] == []
    assert summary["mean"] == pytest.approx(statistics.fmean(values), rel=1e-12)
    assert summary["std"] == pytest.approx(statistics.stdev(values), rel=1e-12)
    assert summary["median"] == statistics.median(values)
    assert summary["ci_low"] < summary["mean"] < summary["ci_high"]
    assert summary["best_seed"] == 2 + values.index(max(values))
    text = out.stdout.decode()
    assert text.count("seed ") >= 3 and "over 3 seeds: mean" in text
    assert "3 of 3 rollouts ran the whole episode" in text  # the lengths of all seeds


def test_batch_needs_sac_and_says_so():
    """--batch trains SAC seeds together: asked of another controller, a typed error
    names the option before anything is compiled."""
    out = robomorph("evaluate", "--rules", FROZEN, "--controller", "mppi", "--seeds", "2",
                    "--batch", "2")  # fmt: skip
    assert out.returncode != 0
    assert b"bad_arguments: --batch 2 trains SAC seeds together" in out.stderr


def test_a_batch_of_seeds_whose_launch_fails_whole_is_split_down_to_single_seeds(
    monkeypatch, capsys
):
    """As a GPU worker splits a batch: a launch that fails as a whole (out of memory) is
    tried again in halves; a seed that fails even alone fails with that failure, the
    others keep their results, in seed order."""
    from robomorph.shared.cli import evaluate as cli_evaluate
    from robomorph.shared.sim import evaluate as sim_evaluate
    from robomorph.shared.sim.config import preset
    from robomorph.shared.sim.result import EvaluationResult

    launches: list[list[int]] = []

    def batch(jobs, config, *, programs=None, cache_dir=None):
        seeds = [j.seed for j in jobs]
        launches.append(seeds)
        if len(seeds) > 1 or seeds == [5]:
            raise sim_evaluate.BatchLaunchError("RESOURCE_EXHAUSTED", code="out_of_memory")
        return [EvaluationResult.failed("stand_in", f"seed {seeds[0]}")]

    monkeypatch.setattr(sim_evaluate, "evaluate_xml_batch", batch)
    config = preset("smoke", controller="sac")
    results = cli_evaluate.evaluate_seeds("<mujoco/>", "<mujoco/>", config, range(4, 7),
                                          batch=4, programs=object())  # fmt: skip
    assert launches == [[4, 5, 6], [4], [5, 6], [5], [6]]  # halves, one after the other
    assert [r.failure.code for r in results] == ["stand_in", "out_of_memory", "stand_in"]
    assert "the launch failed (out_of_memory); trying halves" in capsys.readouterr().err


def test_the_seed_summary_counts_a_failed_seed_apart(tmp_path):
    from robomorph.shared.cli.evaluate import seed_summary, summary_line
    from robomorph.shared.compiler import CompileOptions, compile_design
    from robomorph.shared.design import from_rule_indices, parse_rule_indices
    from robomorph.shared.sim import evaluate_xml, preset
    from robomorph.shared.sim.result import Failure

    design = from_rule_indices(parse_rule_indices(FROZEN))
    xml = compile_design(design, "flat", CompileOptions(self_collisions=True))
    config = preset("smoke", controller="mppi", episode_length=20)
    ok = [evaluate_xml(xml, xml, config, seed=s) for s in (0, 1)]
    failed = ok[0].model_copy(
        update={"status": "failed", "fitness": None, "rollouts": None,
                "failure": Failure(code="nan_state", message="diverged", phase="evaluate")}
    )  # fmt: skip
    summary = seed_summary([ok[0], failed, ok[1]], [0, 1, 2])
    assert summary["n"] == 2 and summary["failed"][0]["seed"] == 1
    assert summary["failed"][0]["code"] == "nan_state"
    assert summary["mean"] == pytest.approx((ok[0].fitness + ok[1].fitness) / 2, rel=1e-12)
    assert "over 2 seeds (1 failed)" in summary_line(summary)
    nothing = seed_summary([failed], [5])
    assert nothing["n"] == 0 and "none succeeded" in summary_line(nothing)


def test_evaluate_and_run_take_the_fitness_per_episode(tmp_path):
    result = tmp_path / "r.json"
    out = robomorph("evaluate", "--rules", FROZEN, "--terrain", "flat", "--controller", "mppi",
                    "--preset", "smoke", "--fitness", "episode", "--json", str(result))  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert json.loads(result.read_text())["config"]["fitness_per"] == "episode"

    db = tmp_path / "run.db"
    out = robomorph(
        "run", "--generations", "1", "--population", "2", "--fitness", "episode", "--db", str(db)
    )
    assert out.returncode == 0, out.stderr
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{db}")
    with engine.connect() as conn:
        [config] = conn.execute(text("SELECT config FROM runs")).scalars().all()
        results = (
            conn.execute(text("SELECT result FROM evaluations WHERE status = 'done'"))
            .scalars()
            .all()
        )
    engine.dispose()
    assert json.loads(config)["sim_overrides"] == {"fitness_per": "episode"}
    assert results and all(json.loads(r)["config"]["fitness_per"] == "episode" for r in results)


def test_embedded_run_without_a_key_uses_the_offline_generator(tmp_path):
    db = tmp_path / "run.db"
    out = robomorph(
        "run", "--terrain", "flat", "--generations", "2", "--population", "3", "--db", str(db)
    )
    assert out.returncode == 0, out.stderr
    assert b"offline mutation generator" in out.stderr and b"CPU-sized budget" in out.stderr
    assert b"completed: best fitness" in out.stdout
    assert db.exists()
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{db}")
    with engine.connect() as conn:
        rows = conn.execute(
            text("SELECT id, picture, video FROM designs WHERE design_id IS NOT NULL")
        ).all()
        best = conn.execute(text(
            "SELECT e.result FROM runs r JOIN evaluations e ON e.design_row = r.best_design"
        )).scalar_one()  # fmt: skip
    engine.dispose()
    # the summary says how long the best design's rollouts lasted (a fall can win eq. 2)
    best = json.loads(best)
    lengths, episode = best["rollouts"]["lengths"], best["config"]["episode_length"]
    full = sum(n >= episode for n in lengths)
    assert (
        f"its evaluation: {full} of {len(lengths)} rollouts ran the whole episode".encode()
        in out.stdout
    )
    assert (b"note: most of its rollouts ended early" in out.stdout) is (2 * full < len(lengths))
    assert rows and all(
        r.picture.startswith(b"\x89PNG") for r in rows
    )  # a picture of every valid design
    assert any(r.video is not None for r in rows)  # the best designs' trained policies on video
    video = tmp_path / "best.mp4"
    made = robomorph("video", str(rows[0].id), "--db", str(db), "-o", str(video))
    assert made.returncode == 0, made.stderr
    assert video.read_bytes()[4:8] == b"ftyp"


def _evaluations(url: str):
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.connect() as conn:
        rows = conn.execute(text(
            "SELECT d.generation, d.slot, d.design_id, d.fitness, e.dispatched_at, e.finished_at "
            "FROM designs d JOIN evaluations e ON e.design_row = d.id ORDER BY d.generation, d.slot"
        )).all()  # fmt: skip
        config = conn.execute(text("SELECT config FROM runs")).scalar_one()
    engine.dispose()
    return rows, json.loads(config) if isinstance(config, str) else config


def _overlaps(rows) -> int:
    spans = sorted((r.dispatched_at, r.finished_at) for r in rows)
    return sum(b[0] < a[1] for a, b in zip(spans, spans[1:], strict=False))


def test_run_with_slots_evaluates_designs_at_once_and_gets_the_same_results(tmp_path):
    """`--slots 2`: two evaluator processes at once (on a GPU, what keeps the card busy
    while a design compiles); the same designs and fitness as the same run's config
    evaluated one at a time in the process (the embedded runner, videos off)."""
    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from robomorph.shared.runconfig import RunConfig

    db = tmp_path / "two.db"
    two = robomorph("run", "--terrain", "flat", "--generations", "1", "--population", "2",
                    "--slots", "2", "--db", str(db))  # fmt: skip
    assert two.returncode == 0, two.stderr
    assert b"2 at once" in two.stderr
    b, config = _evaluations(f"sqlite:///{db}")
    url = f"sqlite:///{tmp_path / 'one.db'}"
    runner = EmbeddedRunner(url)  # one slot: evaluations in this process, one at a time
    runner.run(runner.create([RunConfig.model_validate({**config, "videos": False})]))
    runner.close()
    a, _ = _evaluations(url)
    assert len(a) == 2 and [r[:4] for r in a] == [r[:4] for r in b]
    assert _overlaps(a) == 0 and _overlaps(b) == 1


def test_evaluate_and_run_take_simulation_settings(tmp_path):
    """--sim KEY=VALUE reaches the evaluation as the API's sim_overrides do: here the
    fitness over two MPPI episodes instead of one, with torque motors."""
    result = tmp_path / "r.json"
    out = robomorph("evaluate", "--rules", FROZEN, "--terrain", "flat", "--controller", "mppi",
                    "--preset", "smoke", "--sim", "mppi.episodes=2", "--sim", "actuation=torque",
                    "--json", str(result))  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads(result.read_text())
    assert data["config"]["mppi"]["episodes"] == 2 and len(data["rollouts"]["lengths"]) == 2
    assert data["config"]["actuation"] == "torque"
    assert b"2 rollouts" in out.stdout

    db = tmp_path / "run.db"
    out = robomorph("run", "--generations", "1", "--population", "2", "--db", str(db),
                    "--sim", "mppi.episodes=2", "--fitness", "episode")  # fmt: skip
    assert out.returncode == 0, out.stderr
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{db}")
    with engine.connect() as conn:
        [config] = conn.execute(text("SELECT config FROM runs")).scalars().all()
        results = conn.execute(text("SELECT result FROM evaluations WHERE status = 'done'"))
        results = [json.loads(r) for r in results.scalars().all()]
    engine.dispose()
    assert json.loads(config)["sim_overrides"] == {"mppi.episodes": 2, "fitness_per": "episode"}
    assert results and all(len(r["rollouts"]["lengths"]) == 2 for r in results)


def test_a_run_with_a_bad_setting_stores_nothing(tmp_path):
    db = tmp_path / "run.db"
    out = robomorph("run", "--sim", "sac.reward_scaling=high", "--db", str(db))
    assert out.returncode == 2 and b"sac.reward_scaling" in out.stderr
    assert not db.exists()


def test_run_and_evaluate_take_deterministic_gpu_ops(tmp_path):
    """--deterministic reaches every evaluator process (each result records its
    XLA_FLAGS), and an XLA_FLAGS that turns the ops off is one line, nothing stored."""
    db = tmp_path / "run.db"
    out = robomorph("run", "--generations", "1", "--population", "2", "--slots", "2",
                    "--deterministic", "--db", str(db))  # fmt: skip
    assert out.returncode == 0, out.stderr
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{db}")
    with engine.connect() as conn:
        results = conn.execute(text("SELECT result FROM evaluations WHERE status = 'done'"))
        results = [json.loads(r) for r in results.scalars().all()]
    engine.dispose()
    assert len(results) == 2
    assert all(
        "--xla_gpu_deterministic_ops=true" in r["versions"]["xla_flags"].split() for r in results
    )

    off = {"XLA_FLAGS": "--xla_gpu_deterministic_ops=false"}
    out = robomorph("evaluate", "--rules", FROZEN, "--deterministic", env=off)
    assert out.returncode == 2 and out.stderr.startswith(b"error: bad_arguments:"), out.stderr
    db2 = tmp_path / "off.db"
    out = robomorph("run", "--deterministic", "--db", str(db2), env=off)
    assert out.returncode == 2 and b"xla_gpu_deterministic_ops" in out.stderr
    assert not db2.exists()


def test_recheck_measures_a_runs_top_designs_again_under_its_settings(tmp_path):
    """`recheck` trains the run's best designs again under the run's own settings: on the
    seed the search used, the search's fitness to every digit; on the next, a new draw;
    a design file is measured beside them, and all are ranked by the mean."""
    from robomorph.shared.coordination.evolution_state import evaluation_seed

    db = tmp_path / "run.db"
    made = robomorph("run", "--terrain", "flat", "--generations", "1", "--population", "3",
                     "--sim", "episode_length=60", "--db", str(db))  # fmt: skip
    assert made.returncode == 0, made.stderr
    rows, _ = _evaluations(f"sqlite:///{db}")
    evaluated = sorted((r for r in rows if r.fitness is not None), key=lambda r: -r.fitness)
    best = evaluated[0]
    frozen = tmp_path / "frozen.design"
    frozen.write_bytes(robomorph("design", "convert", "--rules", FROZEN).stdout)
    seed = evaluation_seed(0, best.generation, best.slot)
    out_json = tmp_path / "recheck.json"
    out = robomorph("recheck", "--db", str(db), "--top", "2", "--seed", str(seed), "--seeds",
                    "2", "--with", str(frozen), "--json", str(out_json))  # fmt: skip
    assert out.returncode == 0, out.stderr
    data = json.loads(out_json.read_text())
    assert data["seeds"] == [seed, seed + 1] and data["sim"]["episode_length"] == 60
    top = data["designs"]
    wanted = min(2, len({r.design_id for r in evaluated}))
    assert [d["search_rank"] for d in top] == [*range(1, wanted + 1), None]
    assert top[0]["design_id"] == best.design_id and top[0]["search_fitness"] == best.fitness
    assert top[0]["results"][0]["fitness"] == best.fitness  # the search's draw, repeated
    assert top[-1]["label"] == "frozen.design" and top[-1]["summary"]["n"] == 2
    by_mean = sorted(top, key=lambda d: d["rank_by_mean"])
    means = [d["summary"]["mean"] for d in by_mean]
    assert means == sorted(means, reverse=True)
    text = out.stdout.decode()
    assert "by the mean over 2 seeds:" in text and "the search's best is" in text
    # each seed's result is stored in the run's database, one row a design and seed ...
    stored = _db_rows(db, "SELECT design_id, label, source, search_rank, seed, status, fitness, "
                          "rollouts, full_rollouts FROM rechecks ORDER BY id")  # fmt: skip
    assert [(r.design_id, r.seed) for r in stored] == [
        (d["design_id"], s) for d in top for s in (seed, seed + 1)
    ]
    results = [(d, r) for d in top for r in d["results"]]
    for row, (d, result) in zip(stored, results, strict=True):
        lengths, episode = result["rollouts"]["lengths"], result["config"]["episode_length"]
        assert (row.status, row.fitness, row.search_rank) == (
            "ok",
            result["fitness"],
            d["search_rank"],
        )
        assert (row.rollouts, row.full_rollouts) == (
            len(lengths),
            sum(n >= episode for n in lengths),
        )
        assert row.source == ("file" if d["search_rank"] is None else "run")
    assert f"stored {len(stored)} seed result(s) in the run's database" in text
    # ... and the report draws the run's best by the mean beside the file's design
    report = tmp_path / "report"
    out = robomorph(
        "report", "--db", str(db), "-o", str(report), *_db_rows(db, "SELECT id FROM runs")[0]
    )
    assert out.returncode == 0, out.stderr
    import csv

    with open(report / "versus.csv", newline="") as f:
        drawn = list(csv.DictReader(f))
    ours = max((d for d in top if d["search_rank"]), key=lambda d: d["summary"]["mean"])
    for row, d in zip(drawn[:2], (ours, top[-1]), strict=True):
        assert (row["design_id"], int(row["n"])) == (d["design_id"], 2)
        assert float(row["mean_fitness"]) == pytest.approx(d["summary"]["mean"], rel=1e-12)
        assert float(row["ci_low"]) == pytest.approx(d["summary"]["ci_low"], rel=1e-12)
    assert [r["role"] for r in drawn] == ["best", "file"] + ["other"] * (len(drawn) - 2)
    assert (report / "versus.png").is_file()


def test_recheck_ranking_puts_failed_designs_last_and_names_the_winners_place():
    from robomorph.shared.cli.recheck import Entry, rank_by_mean, ranking_text

    def summary(mean):
        if mean is None:
            return {"n": 0, "failed": [{"seed": 0, "code": "x", "message": "x"}]}
        return {"n": 2, "failed": [], "mean": mean, "std": 0.01, "ci_low": mean - 0.1,
                "ci_high": mean + 0.1}  # fmt: skip

    winner = Entry("a", "da", "", search_fitness=0.4, search_rank=1)
    second = Entry("b", "db", "", search_fitness=0.3, search_rank=2)
    broken = Entry("c", "dc", "", search_fitness=0.2, search_rank=3)
    reference = Entry("ref.design", "dr", "")
    ranked = rank_by_mean(
        [(winner, summary(0.1)), (broken, summary(None)), (second, summary(0.2)),
         (reference, summary(0.15))]
    )  # fmt: skip
    assert [e.label for e, _ in ranked] == ["b", "ref.design", "a", "c"]
    text = ranking_text(ranked, 2)
    assert "the search's best is rank 3 by the mean: 0.4000 in the search, 0.1000" in text
    assert "failed" in text.splitlines()[-2] and "ref.design" in text


def test_run_with_elite_draws_evaluates_the_best_again_and_reports_the_mean(tmp_path):
    db = tmp_path / "draws.db"
    out = robomorph("run", "--terrain", "flat", "--generations", "2", "--population", "2",
                    "--k", "1", "--elite-draws", "2", "--db", str(db))  # fmt: skip
    assert out.returncode == 0, out.stderr
    rows, config = _evaluations(f"sqlite:///{db}")
    assert config["evolution"]["elite_draws"] == 2
    first = [r for r in rows if r.generation == 1]
    again = [r for r in rows if r.generation == 2 and r.slot == 0]
    best_of_first = max(first, key=lambda r: r.fitness)
    assert len(again) == 1 and again[0].design_id == best_of_first.design_id
    draws = [r.fitness for r in rows if r.design_id == best_of_first.design_id]
    assert len(draws) == 2  # an evaluation of its own, on its slot's seed
    mean = (draws[0] + draws[1]) / 2
    new = [r.fitness for r in rows if r.generation == 2 and r.slot == 1 and r.fitness is not None]
    if new and new[0] > mean:  # generation 2's new design beat the mean: Q holds that one
        assert f"best fitness {new[0]} ".encode() in out.stdout
        assert b"note: it has 1 of the 2 evaluations --elite-draws asks" in out.stdout
        assert f"--db {db}` measures".encode() in out.stdout
        assert b"(it entered Q in generation 2 of 2)" in out.stdout
    else:  # the best is ranked by its mean, and the summary says so
        assert f"best fitness {mean} ".encode() in out.stdout
        assert b"its fitness is the mean of 2 evaluations" in out.stdout
        assert b"note: it has" not in out.stdout


def _db_rows(db: Path, query: str) -> list:
    from sqlalchemy import create_engine, text

    engine = create_engine(f"sqlite:///{db}")
    with engine.connect() as conn:
        rows = conn.execute(text(query)).all()
    engine.dispose()
    return rows


def test_a_killed_run_resumes_where_it_stopped_and_completes(tmp_path):
    import os
    import signal
    import time

    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from robomorph.shared.errors import RoboMorphError

    db = tmp_path / "killed.db"
    args = ["--terrain", "flat", "--generations", "2", "--population", "2", "--db", str(db)]
    env = {k: v for k, v in os.environ.items() if k != "OPENAI_API_KEY"}
    first = subprocess.Popen([sys.executable, "-m", "robomorph.shared.cli", "run", *args], cwd=ROOT, env=env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:  # kill it (no chance to clean up) once an evaluation is done and one is running
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            time.sleep(0.5)
            try:
                states = [r[0] for r in _db_rows(db, "SELECT status FROM evaluations")]
            except Exception:  # the file or its tables are not there yet
                continue
            if "done" in states and "running" in states:
                break
        else:
            pytest.fail("the run never had an evaluation done and one running")
        # while it runs, a second runner on the same file is refused
        with pytest.raises(RoboMorphError, match="in use by another robomorph process"):
            EmbeddedRunner(f"sqlite:///{db}")
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=30)
    finally:
        if first.poll() is None:
            first.kill()
    [(run_id, status)] = _db_rows(db, "SELECT id, status FROM runs")
    assert status == "running"  # as the killed process left it

    refused = robomorph("run", "--resume", run_id[:8], "--db", str(db), "--seed", "3")
    assert refused.returncode != 0 and b"drop --seed" in refused.stderr
    out = robomorph("run", "--resume", run_id[:8], "--db", str(db))
    assert out.returncode == 0, out.stderr
    assert f"run {run_id} completed".encode() in out.stdout
    rows = _db_rows(db, "SELECT d.generation, d.slot, d.status, e.status, e.history FROM designs d "
                        "LEFT JOIN evaluations e ON e.design_row = d.id ORDER BY d.generation, d.slot")  # fmt: skip
    assert [(g, s) for g, s, *_ in rows] == [(1, 0), (1, 1), (2, 0), (2, 1)]  # no slot twice
    for _, _, design, evaluation, _ in rows:
        assert design in ("evaluated", "reused", "duplicate", "invalid"), rows
        assert evaluation in ("done", None), rows
    outcomes = [[h["outcome"] for h in json.loads(r[4])] for r in rows if r[4]]
    assert ["interrupted", "ok"] in outcomes  # the killed attempt, then the one that ran
    again = robomorph("run", "--resume", run_id[:8], "--db", str(db))
    assert again.returncode != 0 and b"is completed; nothing to resume" in again.stderr


def test_run_sends_the_users_key_to_the_llm_base_url_it_is_given_and_only_there(tmp_path):
    from tests.llm.fake_openai import SECRET_KEY, FakeOpenAI, Reply

    db = tmp_path / "llm.db"
    clean = {"OPENAI_BASE_URL": "", "ROBOMORPH_LLM_ENDPOINTS": "", "OPENAI_API_KEY": SECRET_KEY}
    with FakeOpenAI(default=Reply("No robot today.")) as llm:
        out = robomorph("run", "--generator", "llm", "--llm-base-url", llm.base_url,
                        "--generations", "1", "--population", "2", "--db", str(db), env=clean)  # fmt: skip
        assert out.returncode == 0, out.stderr
        assert len(llm.requests) == 2
        assert all(r.headers["authorization"] == f"Bearer {SECRET_KEY}" for r in llm.requests)
    assert SECRET_KEY.encode() not in out.stdout + out.stderr + db.read_bytes()

    bad = robomorph("run", "--generator", "llm", "--llm-base-url", "ftp://x/v1", env=clean)
    assert bad.returncode != 0 and b"--llm-base-url" in bad.stderr


def test_resume_refuses_a_run_whose_llm_endpoint_this_command_does_not_allow(tmp_path):
    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from robomorph.shared.db.engine import sqlite_url
    from robomorph.shared.evolution.config import EvolutionConfig
    from robomorph.shared.runconfig import RunConfig

    db = tmp_path / "stopped.db"
    elsewhere = "http://127.0.0.2:9/v1"  # e.g. a file made on another machine
    runner = EmbeddedRunner(sqlite_url(db))
    config = RunConfig(evaluator="synthetic", controller="mppi", preset="smoke", evolution=EvolutionConfig(generator="llm", llm_base_url=elsewhere))  # fmt: skip
    [run_id] = runner.create([config])
    runner.close()
    clean = {"OPENAI_BASE_URL": "", "ROBOMORPH_LLM_ENDPOINTS": "", "OPENAI_API_KEY": "sk-x"}
    out = robomorph("run", "--resume", run_id, "--db", str(db), env=clean)
    assert out.returncode != 0
    assert (
        b"llm_endpoint_not_allowed" in out.stderr
        and f"--llm-base-url {elsewhere}".encode() in out.stderr
    )
