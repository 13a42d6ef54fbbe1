"""A finished multi-seed experiment in a temporary SQLite database, run by the real
scheduler in-process (EmbeddedRunner) with the synthetic evaluator:

- "main": 3 seeds of the mutation generator on flat (MPPI);
- "abl": the random generator on flat, seed 0 (the ablation's second group);
- "ctl": seed 0 again under SAC, so its designs are also evaluated under RL;
- "ridged": one run on another terrain (a main-figure panel without a band).

The flat terrain's best design gets a picture, as a GPU worker would store one.
"""

import io

import pytest
from sqlalchemy import select

from robomorph.shared.coordination.embedded import EmbeddedRunner
from robomorph.shared.db.engine import make_engine, make_session_factory
from robomorph.shared.db.models import DesignRow
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.runconfig import RunConfig


def config(seed, *, generator="mutation", controller="mppi", terrain="flat", experiment="main"):
    # no rendered pictures (software GL is slow): one is stored by hand below
    extra = {"pictures": False} if "pictures" in RunConfig.model_fields else {}
    return RunConfig(
        **extra,
        name=f"{terrain} {generator} {controller} seed {seed}",
        experiment=experiment,
        terrain=terrain,
        evaluator="synthetic",
        controller=controller,
        preset="smoke",
        evolution=EvolutionConfig(generator=generator, generations=3, population=4, k=2, seed=seed),
    )


def tiny_png() -> bytes:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1], [1, 0])
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=20)
    return buf.getvalue()


@pytest.fixture(scope="session")
def experiment(tmp_path_factory):
    path = tmp_path_factory.mktemp("report-db") / "robomorph.db"
    url = f"sqlite:///{path}"
    runner = EmbeddedRunner(url)
    try:
        groups = {
            "main": [config(s) for s in (0, 1, 2)],
            "abl": [config(0, generator="random", experiment="abl")],
            "ctl": [config(0, controller="sac", experiment="ctl")],
            "ridged": [config(3, terrain="ridged", experiment="ridged")],
        }
        ids = {k: runner.create(v) for k, v in groups.items()}
        runner.run([i for v in ids.values() for i in v])
    finally:
        runner.close()
    engine = make_engine(url)
    picture = tiny_png()
    with make_session_factory(engine)() as s:
        flat = ids["main"] + ids["abl"] + ids["ctl"]
        best = s.scalars(
            select(DesignRow)
            .where(DesignRow.run_id.in_(flat), DesignRow.fitness.is_not(None))
            .order_by(DesignRow.fitness.desc(), DesignRow.generation, DesignRow.id)
        ).first()
        best.picture = picture
        s.commit()
    engine.dispose()
    return {"url": url, "path": path, "ids": ids, "picture": picture}
