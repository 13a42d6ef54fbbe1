"""Every run option is defined once, by its pydantic field (`RunConfig`, `EvolutionConfig`,
`robomorph.shared.runconfig.Slots`/`Seeds`/`Batch`): the CLI's options (`robomorph run`, `robomorph worker`),
the API's 422 and the dashboard form's source (`/dashboard/api/options`) agree with it.

Nothing here states a bound, a default or a choice: each is read from the models' JSON
schema (pydantic's own export, what `/openapi.json` publishes). The last test changes a
bound and a default on the model, in a fresh interpreter, and sees all three follow.
"""

from __future__ import annotations

import json
import subprocess
import sys
import typing
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from pydantic import TypeAdapter
from typer.main import get_command
from typer.testing import CliRunner

from robomorph.shared.cli import _register, app
from robomorph.shared.cli.options import CONFIG_OPTIONS
from robomorph.shared.compiler.terrains import terrain_names
from robomorph.shared.evolution.config import EvolutionConfig
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.runconfig import (
    Batch,
    BatchFit,
    CompileAhead,
    RunConfig,
    Seeds,
    Slots,
    default_machine_options,
)
from robomorph.shared.simconfig import controller_names, preset_names
from tests.db.conftest import sqlite_db_url  # noqa: F401
from tests.services.test_api import TOKEN, WORKER, Recorder, small_run

REPO = Path(__file__).resolve().parents[1]
MODELS = {"run": RunConfig, "evolution": EvolutionConfig}
CLI_NAMES = {"model": "llm_model"}  # CLI options named otherwise than their field
ANNOTATED = {"seeds": Seeds, "slots": Slots, "concurrency": Slots, "batch": Batch,
             "batch_fit": BatchFit, "compile_ahead": CompileAhead}  # fmt: skip  # of no model
# --llm-base-url also allows the endpoint it names (the field takes only allowed ones): its
# help is the command's own
OWN = {"llm_base_url"}


def _flat(prop: dict) -> dict:
    branches = [b for b in prop.get("anyOf", [prop]) if b.get("type") != "null"]
    return {**branches[0], **{k: prop[k] for k in ("default", "description") if k in prop}}


def schema(group: str, name: str) -> dict:
    """The JSON schema of one option: `group` is run, evolution, or None (Slots, Seeds)."""
    if group is None:
        return _flat(TypeAdapter(ANNOTATED[name]).json_schema())
    return _flat(MODELS[group].model_json_schema()["properties"][name])


def bounded(group: str) -> list[str]:
    """The numeric fields of a model with a bound."""
    keys = ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum")
    props = MODELS[group].model_json_schema()["properties"]
    return [n for n, p in props.items() if any(k in _flat(p) for k in keys)]


@pytest.fixture(scope="module")
def commands():
    _register()  # the `worker` group comes through its entry point
    root = get_command(app)
    worker = root.commands["worker"]
    return {"run": root.commands["run"], "submit": root.commands["submit"],
            "worker gpu": worker.commands["gpu"], "worker generate": worker.commands["generate"]}  # fmt: skip


def _option_source(command: str, name: str) -> tuple[str | None, str] | None:
    """Where an option of `command` is defined: (group, field name), or None (its own)."""
    if command == "submit":
        return CONFIG_OPTIONS.get(name)
    if command != "run":
        return (None, name) if name in ANNOTATED else None
    name = CLI_NAMES.get(name, name)
    if name in ANNOTATED:
        return None, name
    for group, model in MODELS.items():
        if name in model.model_fields and name not in OWN:
            return group, name
    return None


def _choices(annotation) -> list[str]:
    if typing.get_origin(annotation) is typing.Literal:
        return list(typing.get_args(annotation))
    return [c for a in typing.get_args(annotation) for c in _choices(a)]


@pytest.mark.parametrize("command", ["run", "submit", "worker gpu", "worker generate"])
def test_the_cli_options_are_the_fields(commands, command):
    checked = 0
    for param in commands[command].params:
        source = _option_source(command, param.name)
        if source is None:
            continue  # the command's own (--db, --resume, --fitness, ...)
        spec = schema(*source)
        checked += 1
        assert param.min == spec.get("minimum"), param.name
        assert param.max == spec.get("maximum"), param.name
        if param.name != "concurrency":  # a generate worker's slots are its LLM calls
            assert (spec.get("description") or "") in param.help, param.name
        if command == "submit":  # unset: the config file's value, else the field's default
            default = "none" if spec.get("default") is None else spec["default"]
            assert param.default is None, param.name
            assert f"Default: the config file's, else {default}." in param.help, param.name
        elif param.name in default_machine_options(gpu=True):  # the machine decides: help says
            assert param.default is None
            gpu, cpu = (default_machine_options(gpu=g)[param.name] for g in (True, False))
            assert f"Default: {gpu} on a GPU, {cpu} on a CPU" in param.help, param.name
        elif param.default is not None and param.name != "concurrency":
            assert param.default == spec["default"], param.name
        if "enum" in spec:
            assert _choices(param.type_descriptor.annotation) == spec["enum"], param.name
    assert checked >= (8 if command in ("run", "submit") else 1)


def test_submit_takes_every_option_of_run_that_sets_the_config(commands):
    """`run`'s options that set a field (not this machine's: --slots, --seeds) are
    `submit`'s too, by the same names."""
    submit = {p.name for p in commands["submit"].params}
    fields = {p.name for p in commands["run"].params if _option_source("run", p.name)}
    assert fields - {"slots", "seeds"} <= submit
    assert {"fitness", "sim", "llm_base_url"} <= submit


@pytest.mark.parametrize(
    "option,registry",
    [("terrain", terrain_names), ("controller", controller_names), ("preset", preset_names),
     ("generator", lambda: tuple(schema("evolution", "generator")["enum"]))],
)  # fmt: skip
def test_the_cli_refuses_what_the_registry_lacks_and_names_every_choice(option, registry):
    out = CliRunner().invoke(app, ["run", f"--{option}", "no-such-choice"], env={"COLUMNS": "300"})
    assert out.exit_code == 2
    assert all(f"'{name}'" in out.output for name in registry()), out.output


@pytest.fixture
def api(sqlite_db_url):  # noqa: F811
    from robomorph.services.main import create_app
    from robomorph.shared.db.engine import migrate
    from robomorph.shared.settings import Settings

    migrate(sqlite_db_url)
    application = create_app(Settings(DATABASE_URL=sqlite_db_url), dispatcher=Recorder(),
                             sweeper=False)  # fmt: skip
    with TestClient(application) as client:
        yield client


def _edges(spec: dict) -> list[tuple[object, bool]]:
    """(value, accepted) at and beyond each bound of a numeric schema."""
    step = 1 if spec["type"] == "integer" else 1e-6
    edges = []
    if "minimum" in spec:
        edges += [(spec["minimum"], True), (spec["minimum"] - step, False)]
    if "maximum" in spec:
        edges += [(spec["maximum"], True), (spec["maximum"] + step, False)]
    if "exclusiveMinimum" in spec:
        edges += [(spec["exclusiveMinimum"] + step, True), (spec["exclusiveMinimum"], False)]
    return edges


def _post(api, group: str, name: str, value):
    body = small_run()
    (body if group == "run" else body["evolution"])[name] = value
    return api.post("/v1/runs", json=body, headers=TOKEN)


def test_the_api_takes_every_option_up_to_its_bounds_and_422s_beyond(api):
    for group in MODELS:
        for name in bounded(group):
            for value, accepted in _edges(schema(group, name)):
                r = _post(api, group, name, value)
                where = f"{group}.{name}={value}"
                if accepted:
                    assert r.status_code == 201, (where, r.text)
                else:
                    assert r.status_code == 422, (where, r.text)
                    fields = [e["field"] for e in r.json()["detail"]["errors"]]
                    assert fields == [name if group == "run" else f"evolution.{name}"], where


@pytest.mark.parametrize(
    "name,registry", [("terrain", terrain_names), ("controller", controller_names),
                      ("preset", preset_names)],
)  # fmt: skip
def test_the_api_takes_exactly_the_registrys_names(api, name, registry):
    assert schema("run", name)["enum"] == list(registry())
    r = _post(api, "run", name, "no-such-choice")
    assert r.status_code == 422
    assert all(f"'{choice}'" in r.json()["detail"]["message"] for choice in registry())


def test_a_zero_controller_run_is_the_passive_baseline(api):
    assert _post(api, "run", "controller", "zero").status_code == 201


def test_a_worker_registers_with_the_slots_bounds(api):
    spec = schema(None, "slots")
    for value, accepted in _edges(spec):
        body = {"protocol": PROTOCOL, "name": f"w{value}", "kind": "gpu", "slots": value}
        r = api.post("/v1/internal/workers/register", json=body, headers=WORKER)
        assert (r.status_code < 300) == accepted, (value, r.text)


def test_the_dashboards_form_reads_the_fields_the_api_publishes(api):
    options = api.get("/dashboard/api/options").json()
    published = api.get("/openapi.json").json()["components"]["schemas"]
    for group, model in MODELS.items():
        for name, spec in options["fields"][group].items():
            assert spec == schema(group, name), (group, name)
            openapi = _flat(published[model.__name__]["properties"][name])
            for key in ("minimum", "maximum", "exclusiveMinimum", "default", "enum"):
                mine, theirs = spec.get(key), openapi.get(key)
                if isinstance(mine, int | float) and not isinstance(mine, bool):  # as JS reads
                    mine, theirs = float(mine), float(theirs)  # /openapi.json: 2**63-1 as float
                assert mine == theirs, (group, name, key)
    assert options["fields"]["seeds"] == schema(None, "seeds")
    assert options["terrains"] == list(terrain_names())
    assert options["controllers"] == list(controller_names())
    assert options["presets"] == list(preset_names())
    # the form's number inputs take their bounds and defaults from there, none of their own
    js = (REPO / "services/static/dashboard.js").read_text()
    start = js.index("function runForm")
    form = js[start : js.index("form.addEventListener", start)]
    assert "opts.fields" in form
    for name in ("generations", "population", "k", "seed", "budget_usd", "proposals_in_flight"):
        assert f'evo("{name}")' in form
    for name in bounded("evolution"):
        limit = schema("evolution", name).get("maximum")
        assert f", {limit})" not in form and f", {limit}," not in form, name


# In a fresh interpreter: the population's bound and default and the slots' bound changed on
# the models, as an edit of their one line would, before anything else is imported.
FOLLOW = """
import json, sys
import annotated_types
from typing import get_args
from robomorph.shared.evolution.config import EvolutionConfig
field = EvolutionConfig.model_fields["population"]
field.metadata, field.default = [annotated_types.Ge(2), annotated_types.Le(16)], 5
EvolutionConfig.model_rebuild(force=True)
from robomorph.shared import runconfig
get_args(runconfig.Slots)[1].metadata[:] = [annotated_types.Ge(1), annotated_types.Le(3)]

from fastapi.testclient import TestClient
from typer.main import get_command
from robomorph.shared.cli import _register, app
from robomorph.shared.cli.options import CONFIG_OPTIONS
from robomorph.services.main import create_app
from robomorph.shared.protocol import PROTOCOL
from robomorph.shared.settings import Settings
from robomorph.shared.db.engine import migrate

_register()
cli = {p.name: p for p in get_command(app).commands["run"].params}
gpu = {p.name: p for p in get_command(app).commands["worker"].commands["gpu"].params}
submit = {p.name: p for p in get_command(app).commands["submit"].params}
migrate(sys.argv[1])
class Recorder:
    def send(self, tasks):
        pass
settings = Settings(DATABASE_URL=sys.argv[1])
client = TestClient(create_app(settings, dispatcher=Recorder(), sweeper=False))
body = json.loads(sys.argv[2])
def post(n):
    return client.post("/v1/runs", json={**body, "evolution": {**body["evolution"], "population": n}},
                       headers={"Authorization": "Bearer dev-api-token"}).status_code
def register(n):
    return client.post("/v1/internal/workers/register", json={"protocol": PROTOCOL, "name": f"w{n}", "kind": "gpu", "slots": n},
                       headers={"Authorization": "Bearer dev-worker-token"}).status_code
fields = client.get("/dashboard/api/options").json()["fields"]["evolution"]["population"]
print(json.dumps({
    "cli": [cli["population"].min, cli["population"].max, cli["population"].help],
    "submit": [submit["population"].min, submit["population"].max, submit["population"].help],
    "slots": [cli["slots"].max, gpu["slots"].max],
    "api": [post(1), post(16), post(17)],
    "register": [register(3), register(4)],
    "form": [fields["minimum"], fields["maximum"], fields["default"]],
}))
"""


def test_a_changed_bound_or_default_reaches_the_cli_the_api_and_the_form(sqlite_db_url):  # noqa: F811
    body = {**small_run(), "pictures": False}
    body["evolution"].pop("population")
    done = subprocess.run(
        [sys.executable, "-c", FOLLOW, sqlite_db_url, json.dumps(body)],
        cwd=REPO, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout.strip().splitlines()[-1])
    low, high, help_text = seen["cli"]
    assert (low, high) == (2, 16) and "Default: 5 on a GPU" in help_text
    low, high, help_text = seen["submit"]
    assert (low, high) == (2, 16) and "Default: the config file's, else 5." in help_text
    assert seen["slots"] == [3, 3]
    assert seen["api"] == [422, 201, 422]
    assert seen["register"] == [200, 422]
    assert seen["form"] == [2, 16, 5]


def test_slots_default_to_one_on_the_cpu_and_several_on_a_gpu():
    from robomorph.shared.runconfig import GPU_SLOTS

    assert default_machine_options(gpu=False)["slots"] == 1
    assert default_machine_options(gpu=True)["slots"] == GPU_SLOTS > 1


def test_proposals_in_flight_is_one_option_everywhere(commands, api):
    """The window of a run: the `run` option, the API's field and its 422, the form's input."""
    spec = schema("evolution", "proposals_in_flight")
    (param,) = [p for p in commands["run"].params if p.name == "proposals_in_flight"]
    assert (param.min, param.max, param.default) == (
        spec["minimum"],
        spec["maximum"],
        spec["default"],
    )
    assert spec["default"] >= 16
    r = _post(api, "evolution", "proposals_in_flight", spec["maximum"] + 1)
    assert r.status_code == 422
    assert [e["field"] for e in r.json()["detail"]["errors"]] == ["evolution.proposals_in_flight"]
    created = _post(api, "evolution", "proposals_in_flight", 7).json()
    assert created["config"]["evolution"]["proposals_in_flight"] == 7
    assert (
        api.get("/dashboard/api/options").json()["fields"]["evolution"]["proposals_in_flight"]
        == spec
    )
