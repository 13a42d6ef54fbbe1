"""The report's tables as pure functions of records."""

import pytest

from robomorph.shared.evolution.metrics import mean_confidence_interval
from robomorph.shared.report import data as D
from robomorph.shared.report.html import ReportPage, Section, image_mime, render


def run(
    run_id, seed=0, curve=(1.0, 2.0), *, terrain="flat", experiment="e", name=None, **evolution
):
    evo = {"generator": "mutation", "seed": seed, "few_shot_mode": "evolve", "fitness_in_prompt": False,
           "llm_model": "gpt-4o", **evolution}  # fmt: skip
    config = {"terrain": terrain, "controller": "mppi", "name": name, "experiment": experiment,
              "evolution": evo}  # fmt: skip
    gens = tuple(
        D.GenerationPoint(number=i + 1, status="done", best_fitness=v, max_fitness=v)
        for i, v in enumerate(curve)
    )
    return D.RunRecord(id=run_id, name=name, experiment=experiment, status="completed", seed=seed,
                       config=config, generations_total=len(curve), best_fitness=curve[-1],
                       generations=gens)  # fmt: skip


def test_auto_groups_name_the_differing_fields_and_ignore_seeds():
    runs = [run("a", 0), run("b", 1), run("c", 0, llm_model="gpt-4o-mini")]
    labels = D.group_labels(runs)
    assert labels == {
        "a": "llm_model=gpt-4o",
        "b": "llm_model=gpt-4o",
        "c": "llm_model=gpt-4o-mini",
    }
    assert set(D.group_labels(runs[:2]).values()) == {"e"}  # only seeds differ: the experiment
    assert D.group_labels(runs, "run")["a"] == "a"
    assert D.group_labels(runs, "experiment") == {"a": "e", "b": "e", "c": "e"}


def test_evolution_strategies_are_named_like_the_paper():
    runs = [run("a"), run("b", few_shot_mode="zero_shot"), run("c", fitness_in_prompt=True)]
    assert D.group_labels(runs) == {
        "a": "evolution_without_fitness", "b": "zero_shot", "c": "evolution_with_fitness",
    }  # fmt: skip
    assert D.group_labels(runs, "few_shot_mode")["b"] == "zero_shot"


def test_group_by_unknown_field_lists_the_choices():
    with pytest.raises(D.RoboMorphError) as err:
        D.group_labels([run("a")], "nope")
    assert err.value.code == "bad_arguments" and "few_shot_mode" in err.value.message


def test_main_table_uses_the_t_interval_and_a_lone_run_has_none():
    runs = [run("a", 0, (1.0, 2.0)), run("b", 1, (3.0, None)), run("c", 2, (2.0, 4.0))]
    table = D.main_table(runs, {r.id: "g" for r in runs})
    rows = table.records()
    assert [r["n"] for r in rows] == [3, 2]
    mean, low, high = mean_confidence_interval([1.0, 3.0, 2.0])
    assert (rows[0]["mean_best_fitness"], rows[0]["ci_low"], rows[0]["ci_high"]) == (
        mean,
        low,
        high,
    )
    lone = D.main_table(runs[:1], {"a": "g"}).records()
    assert [r["ci_low"] for r in lone] == [None, None]


def test_ablation_uses_the_last_generation_with_a_fitness():
    runs = [run("a", 0, (1.0, 2.0)), run("b", 1, (3.0, None)), run("c", 2, (None, None))]
    table = D.ablation_table(runs, {r.id: "g" for r in runs})
    (row,) = table.records()
    assert row["final_best_fitness"] == (2.0, 3.0) and row["n"] == 2
    assert "c" in table.note


def test_controllers_read_the_result_config_and_need_two_controllers():
    runs = [run("a")]
    designs = [D.DesignRecord(row_id=i, run_id="a", generation=1, slot=i, status="evaluated",
                              design_id="x" if i < 3 else "y", fitness=1.0) for i in range(4)]  # fmt: skip
    assert (
        D.evaluation_controller({"config": {"controller": "sac"}}, {"controller": "mppi"}) == "sac"
    )
    assert D.evaluation_controller({"status": "ok"}, {"controller": "mppi"}) == "mppi"
    evs = [
        D.EvaluationRecord(1, "a", 0, "x", "done", 1.0, "sac"),
        D.EvaluationRecord(2, "a", 1, "x", "done", 2.0, "sac"),
        D.EvaluationRecord(3, "a", 2, "x", "done", 0.5, "mppi"),
        D.EvaluationRecord(4, "a", 3, "y", "done", 9.0, "mppi"),  # one controller only
        D.EvaluationRecord(5, "a", 2, "x", "failed", None, "ppo"),
    ]
    rows = D.controller_table(runs, designs, evs).records()
    assert [(r["design_id"], r["controller"], r["n"]) for r in rows] == [
        ("x", "sac", 2),
        ("x", "mppi", 1),
    ]
    assert rows[0]["ci_low"] is not None and rows[1]["ci_low"] is None
    empty = D.controller_table(runs, designs, evs[3:])
    assert not D.controller_table_has_data(empty) and empty.records()[0]["note"]


def test_top_designs_count_a_design_once_at_its_best():
    runs = [run("a"), run("b", 1)]
    rows = [
        D.DesignRecord(1, "a", 1, 0, "evaluated", "x", 1.0),
        D.DesignRecord(2, "b", 1, 0, "evaluated", "x", 3.0),
        D.DesignRecord(3, "b", 2, 0, "reused", "x", 3.0, has_picture=False),
        D.DesignRecord(4, "a", 2, 1, "evaluated", "y", 2.0, has_picture=True),
        D.DesignRecord(5, "a", 2, 2, "invalid", None, None),
    ]
    tops = D.top_designs(
        runs, rows + [D.DesignRecord(6, "a", 3, 0, "evaluated", "x", None, has_picture=True)]
    )
    assert [(t.design.design_id, t.design.row_id, t.occurrences) for t in tops] == [
        ("x", 2, 3),
        ("y", 4, 1),
    ]
    assert tops[0].picture_row == 6 and tops[1].picture_row == 4


def test_csv_keeps_full_precision_and_lists():
    t = D.Table("t", ("a", "b", "c"))
    t.add(a=0.1 + 0.2, b=(1, 2.5), c=None)
    assert D.csv_text(t) == "a,b,c\n0.30000000000000004,1 2.5,\n"


def test_page_escapes_database_strings():
    evil = run("a", name="<img src=https://x.example/p.png>")
    page = render(ReportPage(title="<t>", generated_at=__import__("datetime").datetime(2026, 1, 1),
                             runs=[evil], sections=[Section("main", "Main", "c", D.Table("main", ("x",)), None)]))  # fmt: skip
    assert "<img src=https" not in page and "&lt;img src=https://x.example" in page
    assert image_mime(b"\x89PNG\r\n\x1a\nxx") == "image/png" and image_mime(b"<svg") is None


def test_every_figure_draws_from_its_table_even_when_empty():
    from robomorph.shared.report import figures as F

    runs = [
        run("a", 0, (1.0, 2.0)),
        run("b", 1, (1.5, 2.5)),
        run("c", 0, (1.0, 1.2), generator="random"),
    ]
    designs = [
        D.DesignRecord(i, r.id, 1, i, "evaluated", f"d{i}", 1.0 + i) for i, r in enumerate(runs)
    ]
    labels = D.group_labels(runs)
    tops = D.top_designs(runs, designs)
    pngs = [
        F.main_figure(D.main_table(runs, D.group_labels(runs, ignore={"terrain"}))),
        F.best_seed_figure(D.best_seed_table(runs)),
        F.top_designs_figure(D.top_designs_table(tops)),  # no pictures: bars
        F.top_designs_figure(D.top_designs_table(tops), {1: b"not a png"}),
        F.ablation_figure(D.ablation_table(runs, labels)),
        F.controllers_figure(D.controller_table(runs, designs, [])),
        F.main_figure(D.main_table([], {})),
        F.ablation_figure(D.ablation_table([], {})),
        F.top_designs_figure(D.top_designs_table([])),
    ]
    assert all(p.startswith(b"\x89PNG\r\n\x1a\n") for p in pngs)


def test_a_top_design_whose_rollouts_mostly_fell_is_marked_only_under_eq_2():
    from robomorph.shared.report.html import _lengths_line

    fell = D.DesignRecord(1, "a", 1, 0, "evaluated", "x", 0.5, rollouts=128, full_rollouts=7,
                          median_length=14, fitness_per="rollout")  # fmt: skip
    assert (
        "class='warn lengths'>7 of 128 rollouts ran the whole episode (most ended early"
        in _lengths_line(fell)
    )
    walked = D.DesignRecord(2, "a", 1, 1, "evaluated", "y", 0.2, rollouts=128, full_rollouts=128,
                            median_length=1000, fitness_per="rollout")  # fmt: skip
    assert "class='muted lengths'>128 of 128" in _lengths_line(walked)
    per_episode = D.DesignRecord(3, "a", 1, 2, "evaluated", "z", 0.01, rollouts=128, full_rollouts=7,
                                 median_length=14, fitness_per="episode")  # fmt: skip
    assert "muted" in _lengths_line(per_episode) and "most ended early" not in _lengths_line(
        per_episode
    )
    assert _lengths_line(D.DesignRecord(4, "a", 1, 3, "evaluated", "w", 0.0)) == ""


def test_top_designs_rank_a_design_evaluated_again_by_the_mean_of_its_evaluations():
    runs = [run("a")]
    rows = [
        D.DesignRecord(1, "a", 1, 0, "evaluated", "z", 4.0),  # a lucky first evaluation
        D.DesignRecord(2, "a", 1, 1, "evaluated", "x", 3.0),
        D.DesignRecord(3, "a", 2, 0, "evaluated", "z", 0.0),  # drawn again (elite_draws)
        D.DesignRecord(4, "a", 2, 1, "reused", "z", 2.0),
    ]
    tops = D.top_designs(runs, rows)
    assert [
        (t.design.design_id, t.design.row_id, t.design.fitness, t.occurrences) for t in tops
    ] == [
        ("x", 2, 3.0, 1),
        ("z", 1, 2.0, 3),
    ]


def recheck(i, run_id, design_id, seed, fitness, *, source="run", settings="h1", **fields):
    return D.RecheckRecord(
        id=i, run_id=run_id, design_id=design_id, label=fields.pop("label", design_id),
        source=source, terrain=fields.pop("terrain", "flat"),
        controller=fields.pop("controller", "mppi"), preset="smoke", fitness_per="rollout",
        settings_hash=settings, seed=seed, status="ok" if fitness is not None else "failed",
        fitness=fitness, **fields,
    )  # fmt: skip


def test_versus_puts_each_runs_best_by_the_recheck_mean_against_the_file_designs():
    runs = [run("a"), run("b", 1)]
    rg = {"source": "file", "label": "robogrammar-flat.design"}
    rechecks = [
        recheck(1, "a", "x", 0, 0.1), recheck(2, "a", "x", 1, 0.3),
        recheck(3, "a", "y", 0, 0.5), recheck(4, "a", "y", 1, 0.1),
        recheck(5, "a", "y", 1, 0.4, rollouts=4, full_rollouts=1),  # seed 1 again: the later counts
        recheck(6, "a", "y", 2, None, error_code="nan_state"),
        recheck(7, "a", "y", 3, None, error_code="interrupted"),
        recheck(8, "a", "rg", 0, 0.2, **rg), recheck(9, "b", "rg", 1, 0.6, **rg),  # one file row
        recheck(10, "b", "z", 0, 0.05),
        recheck(11, "a", "rg", 0, 0.9, settings="h2", **rg),  # other settings: another panel
        recheck(12, "a", "rg", 0, 0.7, controller="sac", **rg),
        recheck(13, "gone", "rg", 0, 9.0, **rg),  # a run not in the report
    ]  # fmt: skip
    rows = D.versus_table(runs, rechecks).records()
    got = [(r["controller"], r["settings"], r["role"], r["design_id"], r["runs"]) for r in rows]
    assert got == [
        ("sac", "h1", "file", "rg", ("a",)),
        ("mppi", "h1", "best", "y", ("a",)),
        ("mppi", "h1", "best", "z", ("b",)),
        ("mppi", "h1", "file", "rg", ("a", "b")),
        ("mppi", "h1", "other", "x", ("a",)),
        ("mppi", "h2", "file", "rg", ("a",)),
    ]
    y = rows[1]
    mean, low, high = mean_confidence_interval([0.5, 0.4])
    assert (y["n"], y["failed"], y["interrupted"], y["seeds"]) == (2, 1, 1, (0, 1))
    assert (y["mean_fitness"], y["ci_low"], y["ci_high"]) == (mean, low, high)
    assert (y["rollouts"], y["full_rollouts"], y["full_share"]) == (4, 1, 0.25)
    assert rows[2]["ci_low"] is None and rows[2]["full_share"] is None  # one seed: no interval
    assert rows[3]["fitness"] == (0.2, 0.6) and rows[3]["label"] == "robogrammar-flat.design"
    assert rows[1]["family"] == "MPC" and rows[0]["family"] == "RL"
    empty = D.versus_table(runs, [])
    assert not D.versus_table_has_data(empty) and empty.records()[0]["note"] == D.NO_RECHECKS

    from robomorph.shared.report import figures as F

    for table in (D.versus_table(runs, rechecks), empty):
        assert F.versus_figure(table).startswith(b"\x89PNG\r\n\x1a\n")
