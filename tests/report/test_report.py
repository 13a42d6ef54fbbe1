"""`robomorph report` end to end: a finished experiment in SQLite, the CLI, every figure
and its CSV, a self-contained page, and the main figure's numbers against the API."""

import csv
import math
import re
import statistics

import pytest
from fastapi.testclient import TestClient

import robomorph.shared.cli.recheck  # noqa: F401  (registers `recheck`)
import robomorph.shared.cli.report  # noqa: F401  (registers `report`)
from robomorph.services.main import create_app
from robomorph.shared.cli import main
from robomorph.shared.evolution.metrics import mean_confidence_interval
from robomorph.shared.settings import Settings

FIGURES = ("main", "best_seed", "top_designs", "ablation", "controllers")


class Recorder:
    def __init__(self):
        self.sent = []

    def send(self, tasks):
        self.sent.extend(tasks)


def read_csv(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def num(text):
    return None if text == "" else float(text)


def all_ids(experiment):
    return [i for ids in experiment["ids"].values() for i in ids]


@pytest.fixture(scope="module")
def report(experiment, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    rc = main(["report", *all_ids(experiment), "-o", str(out), "--db", str(experiment["path"])])
    assert rc == 0
    return out


@pytest.fixture(scope="module")
def api(experiment):
    app = create_app(Settings(DATABASE_URL=experiment["url"]), dispatcher=Recorder(), sweeper=False)
    with TestClient(app) as client:
        yield client


def api_best_curve(api, run_id):
    gens = api.get(f"/v1/runs/{run_id}/generations")
    assert gens.status_code == 200, gens.text
    return {g["number"]: g["stats"] for g in gens.json()}


def test_every_figure_has_its_png_and_csv(report):
    for key in FIGURES:
        png = report / f"{key}.png"
        assert png.read_bytes().startswith(b"\x89PNG\r\n\x1a\n"), key
        rows = read_csv(report / f"{key}.csv")
        assert rows, key
    assert (report / "report.html").is_file()


def test_the_page_is_self_contained(report, experiment):
    page = (report / "report.html").read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", page, re.I)
    assert "http://" not in page and "https://" not in page
    assert "<script" not in page.lower() and "<link" not in page.lower()
    sources = re.findall(r"""src\s*=\s*["']([^"']*)""", page)
    assert len(sources) >= len(FIGURES) + 1  # the figures and the design picture
    assert all(s.startswith("data:image/") for s in sources)
    import base64

    assert base64.b64encode(experiment["picture"]).decode() in page  # the design picture
    for key in FIGURES:
        assert f'download="{key}.csv"' in page
    assert "make_robot robot =&gt; head" in page  # design text, escaped


def test_main_figure_data_matches_the_api(report, experiment, api):
    rows = read_csv(report / "main.csv")
    main_ids = experiment["ids"]["main"]
    curves = {run_id: api_best_curve(api, run_id) for run_id in main_ids}
    group = [r for r in rows if r["terrain"] == "flat" and set(r["runs"].split()) == set(main_ids)]
    assert [int(r["generation"]) for r in group] == [1, 2, 3]
    for r in group:
        g = int(r["generation"])
        values = [curves[i][g]["best_fitness"] for i in main_ids]
        assert int(r["n"]) == 3
        assert num(r["mean_best_fitness"]) == pytest.approx(statistics.fmean(values), rel=1e-12)
        mean, low, high = mean_confidence_interval(values, 0.95)
        assert num(r["ci_low"]) == pytest.approx(low, rel=1e-12)
        assert num(r["ci_high"]) == pytest.approx(high, rel=1e-12)
        assert num(r["ci_low"]) <= num(r["mean_best_fitness"]) <= num(r["ci_high"])
    # a group of one run: its curve is the API's, and it has no band
    (ridged,) = experiment["ids"]["ridged"]
    curve = api_best_curve(api, ridged)
    lone = [r for r in rows if r["terrain"] == "ridged"]
    assert [num(r["mean_best_fitness"]) for r in lone] == [
        curve[g]["best_fitness"] for g in (1, 2, 3)
    ]
    assert all(r["ci_low"] == "" and r["ci_high"] == "" and r["n"] == "1" for r in lone)
    # the 3-seed, random and SAC runs on flat are separate lines (they differ in config)
    assert len({r["group"] for r in rows if r["terrain"] == "flat"}) == 3


def test_best_seed_is_the_api_curve_of_the_best_run(report, experiment, api):
    rows = read_csv(report / "best_seed.csv")
    flat = [i for k in ("main", "abl", "ctl") for i in experiment["ids"][k]]
    finals = {i: api.get(f"/v1/runs/{i}").json()["best_fitness"] for i in flat}
    mine = [r for r in rows if r["terrain"] == "flat"]
    chosen = mine[0]["run"]
    assert finals[chosen] == max(finals.values())
    stats = api_best_curve(api, chosen)
    for r in mine:
        g = int(r["generation"])
        assert num(r["best_fitness"]) == stats[g]["best_fitness"]
        assert num(r["max_fitness"]) == stats[g]["max_fitness"]


def test_top_designs_are_the_best_distinct_designs(report, experiment, api):
    rows = [r for r in read_csv(report / "top_designs.csv") if r["terrain"] == "flat"]
    assert [int(r["rank"]) for r in rows] == [1, 2, 3, 4, 5]
    fitness = [float(r["fitness"]) for r in rows]
    assert fitness == sorted(fitness, reverse=True)
    assert len({r["design_id"] for r in rows}) == 5
    flat = [i for k in ("main", "abl", "ctl") for i in experiment["ids"][k]]
    best = max(api.get(f"/v1/runs/{i}").json()["best_fitness"] for i in flat)
    assert fitness[0] == best
    assert rows[0]["has_picture"] == "true" and rows[0]["text"].startswith("title:")


def test_ablation_bars_are_final_best_means_with_ci(report, experiment, api):
    rows = read_csv(report / "ablation.csv")
    main_ids = experiment["ids"]["main"]
    (row,) = [r for r in rows if set(r["runs"].split()) == set(main_ids)]
    finals = [api_best_curve(api, i)[3]["best_fitness"] for i in main_ids]
    mean, low, high = mean_confidence_interval(finals)
    assert int(row["n"]) == 3
    assert num(row["mean_final_best_fitness"]) == pytest.approx(mean, rel=1e-12)
    assert num(row["ci_low"]) == pytest.approx(low) and num(row["ci_high"]) == pytest.approx(high)
    labels = {r["group"] for r in rows}
    assert len(labels) == 4 and any("generator=random" in g for g in labels)


def test_controllers_compare_the_same_designs_under_rl_and_mpc(report, experiment):
    rows = read_csv(report / "controllers.csv")
    assert rows and all(r["note"] == "" for r in rows)
    by_design = {}
    for r in rows:
        by_design.setdefault((r["terrain"], r["design_id"]), {})[r["controller"]] = r
    assert by_design
    for per in by_design.values():
        assert set(per) == {"sac", "mppi"}
        assert per["sac"]["family"] == "RL" and per["mppi"]["family"] == "MPC"
        assert all(math.isfinite(float(r["mean_fitness"])) for r in per.values())


def test_without_controller_data_the_figure_is_skipped(experiment, tmp_path, capsys):
    out = tmp_path / "r"
    rc = main(["report", "-e", "main", "-o", str(out), "--database-url", experiment["url"]])
    assert rc == 0
    assert not (out / "controllers.png").exists()
    (row,) = read_csv(out / "controllers.csv")
    assert row["design_id"] == "" and "more than one controller" in row["note"]
    page = (out / "report.html").read_text()
    assert "Figure skipped" in page and "more than one controller" in page
    err = capsys.readouterr().err
    assert "controllers figure skipped" in err
    # nor any recheck: no versus figure, a note in its CSV and on the page
    assert "versus figure skipped" in err and not (out / "versus.png").exists()
    (row,) = read_csv(out / "versus.csv")
    assert row["design_id"] == "" and "no recheck is stored" in row["note"]
    assert "no recheck is stored" in page
    # one group: the ablation has a single bar, the main figure a single band
    assert len(read_csv(out / "ablation.csv")) == 1
    assert {r["group"] for r in read_csv(out / "main.csv")} == {"main"}


def test_group_by_a_config_field_and_run_id_prefixes(experiment, tmp_path):
    ids = experiment["ids"]["main"] + experiment["ids"]["abl"]
    out = tmp_path / "g"
    prefixes = [i[:8] for i in ids]
    rc = main(
        [
            "report",
            *prefixes,
            "-o",
            str(out),
            "--db",
            str(experiment["path"]),
            "--group-by",
            "generator",
        ]
    )
    assert rc == 0
    groups = [r["group"] for r in read_csv(out / "ablation.csv")]
    assert groups == ["generator=mutation", "generator=random"]


def one_error_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


def test_unknown_run_is_one_readable_line(experiment, tmp_path, capsys):
    rc = main(["report", "nope1234", experiment["ids"]["main"][0], "-o", str(tmp_path / "x"),
               "--db", str(experiment["path"])])  # fmt: skip
    assert rc == 2
    line = one_error_line(capsys)
    assert line == "error: not_found: no run 'nope1234'"
    assert not (tmp_path / "x").exists()


def test_other_errors_are_one_line(experiment, tmp_path, capsys):
    out = str(tmp_path / "x")
    assert main(["report", "abcd1234", "-o", out, "--db", str(tmp_path / "missing.db")]) == 2
    assert "not_found: no database file" in one_error_line(capsys)
    assert main(["report", "-o", out, "--db", str(experiment["path"])]) == 2
    assert "bad_arguments" in one_error_line(capsys)
    ids = experiment["ids"]["main"]
    assert (
        main(["report", *ids, "-o", out, "--db", str(experiment["path"]), "--group-by", "colour"])
        == 2
    )
    line = one_error_line(capsys)
    assert "bad_arguments: unknown --group-by field 'colour'" in line and "generator" in line
    assert main(["report", *ids, "-o", out, "--db", "a.db", "--database-url", "sqlite://"]) == 2
    assert "not both" in one_error_line(capsys)
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    assert main(["report", "abcd1234", "-o", out, "--db", str(empty)]) == 2
    line = one_error_line(capsys)
    assert "database_error" in line and str(empty) not in line
    assert not (tmp_path / "x").exists()  # nothing written after an error


def test_a_run_without_finished_generations_still_reports(tmp_path, capsys):
    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from tests.report.conftest import config

    url = f"sqlite:///{tmp_path / 'pending.db'}"
    runner = EmbeddedRunner(url)
    (run_id,) = runner.create([config(0, experiment="pending")])
    runner.close()
    out = tmp_path / "p"
    assert main(["report", run_id, "-o", str(out), "--database-url", url, "--top", "3"]) == 0
    err = capsys.readouterr().err
    assert f"not completed (figures show what is finished): {run_id[:8]}" in err
    assert read_csv(out / "main.csv") == [] and read_csv(out / "ablation.csv") == []
    page = (out / "report.html").read_text()
    assert "no run has a finished generation yet" in page
    assert (out / "main.png").read_bytes().startswith(b"\x89PNG")
    assert main(["report", run_id, "-o", str(out), "--database-url", url, "--top", "0"]) == 2
    assert "bad_arguments: --top must be at least 1" in one_error_line(capsys)


def test_top_designs_say_how_long_their_rollouts_lasted(tmp_path):
    """A run with the real simulator (MPPI on native MuJoCo): each top design's row and
    card carry how many of its fitness rollouts ran the whole episode, read from the
    stored evaluation (eq. 2 scores a fall at its speed)."""
    import json

    from sqlalchemy import select

    from robomorph.shared.coordination.embedded import EmbeddedRunner
    from robomorph.shared.db.engine import make_engine, make_session_factory
    from robomorph.shared.db.models import Evaluation
    from robomorph.shared.evolution.config import EvolutionConfig
    from robomorph.shared.runconfig import RunConfig

    db = tmp_path / "sim.db"
    url = f"sqlite:///{db}"
    runner = EmbeddedRunner(url)
    try:
        [run_id] = runner.create([RunConfig(
            terrain="flat", controller="mppi", preset="smoke", pictures=False, videos=False,
            evolution=EvolutionConfig(generator="mutation", generations=1, population=3, k=2, seed=1),
        )])  # fmt: skip
        runner.run([run_id])
    finally:
        runner.close()
    engine = make_engine(url)
    with make_session_factory(engine)() as s:
        results = {row: json.loads(r) if isinstance(r, str) else r for row, r in s.execute(
            select(Evaluation.design_row, Evaluation.result).where(Evaluation.status == "done")
        )}  # fmt: skip
    engine.dispose()
    assert results
    out = tmp_path / "report"
    assert main(["report", run_id, "-o", str(out), "--db", str(db)]) == 0
    rows = read_csv(out / "top_designs.csv")
    assert rows and all(int(r["design_row"]) in results for r in rows)
    for r in rows:
        result = results[int(r["design_row"])]
        lengths, episode = result["rollouts"]["lengths"], result["config"]["episode_length"]
        assert int(r["rollouts"]) == len(lengths)
        assert int(r["full_rollouts"]) == sum(n >= episode for n in lengths)
        assert float(r["median_length"]) == statistics.median(lengths)
    page = (out / "report.html").read_text()
    assert page.count("rollouts ran the whole episode") == len(rows)


def test_recheck_errors_are_one_line_and_name_what_is_wrong(experiment, tmp_path, capsys):
    db = str(experiment["path"])
    assert main(["recheck", "--db", str(tmp_path / "missing.db")]) == 2
    assert "not_found: no database file" in one_error_line(capsys)
    assert main(["recheck", "--db", db]) == 2  # several runs and none named
    line = one_error_line(capsys)
    assert f"bad_arguments: the database holds {len(all_ids(experiment))} runs; name one" in line
    assert main(["recheck", "nope1234", "--db", db]) == 2
    assert one_error_line(capsys) == "error: not_found: no run 'nope1234'"
    run = experiment["ids"]["main"][0]
    assert main(["recheck", run[:8], "--db", db]) == 2  # its fitness came from no simulation
    assert "used the synthetic evaluator" in one_error_line(capsys)
