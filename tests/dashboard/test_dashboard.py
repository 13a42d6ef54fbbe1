"""The dashboard in a real browser against a real coordinator: the run page follows a run
as it advances and stops polling when it ends; the design, workers and runs pages; the
experiment curve; top designs at the mean of their evaluations; nothing is fetched from outside; API strings are never parsed as HTML."""

from __future__ import annotations

import math
import time
from pathlib import Path

import httpx
import pytest
from sqlalchemy import select

from robomorph.shared.coordination import outbox
from robomorph.shared.db.models import DesignRow, Evaluation, Run
from tests.dashboard.conftest import picture_b64, png, run_config

XSS = '<img src=x onerror="window.__xss=1"><script>window.__xss=2</script>'
PROMPT = {
    "version": "v1",
    "hash": "0123abcd",
    "messages": [
        {"role": "system", "content": "You design robots with the grammar."},
        {"role": "user", "content": "Improve <these> designs & explain </pre> why."},
    ],
}
TRAINING = [[0, -1.0], [2000, 0.4], [4000, 1.1], [6000, 1.6], [8000, 1.8]]
ROLLOUTS = {"lengths": [500, 500, 480, 500], "averages": [0.8, 1.1, 0.9, 1.0], "std": 0.11, "min": 0.8, "max": 1.1, "nonfinite": 0}  # fmt: skip
# the evaluation's settings, as a real result carries them (how long a whole episode is)
EVAL_CONFIG = {"episode_length": 500, "fitness_per": "rollout"}
# a policy that falls forward in a few steps: eq. 2 scores the speed of its fall
DIVE = {"lengths": [12, 14, 500, 9], "averages": [0.6, 0.5, 0.01, 0.7], "std": 0.27, "min": 0.01, "max": 0.7, "nonfinite": 0}  # fmt: skip


def tamper(slot: int, proposal: dict) -> dict:
    """Make generation 1 look like an LLM's: a prompt and a cost on every slot, hostile
    reasoning on slot 0, an invalid design on slot 2."""
    proposal["prompt"] = PROMPT
    proposal["raw_reply"] = f"REPLY {XSS}"
    proposal["usage"] = {"model": "gpt-4o", "prompt_tokens": 1000, "completion_tokens": 500, "cost_usd": 0.0125}  # fmt: skip
    if slot == 0:
        proposal["reasoning"] = f"Longer legs. {XSS}"
    if slot == 2:
        proposal["text"] = f"1. make_robot robot => {XSS}"
    return proposal


def wait_text(page, selector: str, text: str, timeout: float = 8000) -> None:
    page.wait_for_function(
        "([sel, text]) => { const n = document.querySelector(sel); return !!n && n.textContent.includes(text); }",
        arg=[selector, text], timeout=timeout,
    )  # fmt: skip


def test_run_page_follows_a_run_and_stops_polling_when_it_completes(
    coordinator, open_page, artifacts
):
    t0 = time.monotonic()
    bench = coordinator.bench
    bench.worker("gpu-a", slots=2)
    run_id, tasks = bench.start(run_config(name="dash-demo", generations=2, population=3))
    evals = []
    for t in tasks:
        evals += bench.generate(t, tamper)
    assert len(evals) == 2  # slot 2 is invalid
    first, second = sorted(evals, key=lambda e: e.evaluation)
    # one evaluation done (with a picture, a training curve and rollouts), one training
    payload = bench.claim(first)
    bench.complete(first, payload, {"picture_b64": picture_b64(), "training_curve": TRAINING, "rollouts": ROLLOUTS})  # fmt: skip
    bench.claim(second)
    bench.heartbeat(second, {"phase": "train", "env_steps": 4000, "total_env_steps": 10000, "reward": 0.7, "eta_s": 12.0})  # fmt: skip
    with coordinator.sessions() as s:
        pictured = s.scalars(select(DesignRow).where(DesignRow.picture.is_not(None))).one()

    page, watch = open_page(f"/runs/{run_id}")
    # in progress: generation 1 of 2, two of three designs done, one training on gpu-a
    page.wait_for_selector("#run-status[data-status=running]")
    wait_text(page, "#run-generation", "generation 1 / 2")
    wait_text(page, "#poll-status", "every 2 s")
    gen1 = page.locator(".gen-row[data-generation='1']")
    assert "2 / 3 designs done" in gen1.inner_text()
    assert (
        gen1.locator(".seg.st-evaluated").count() == 1
        and gen1.locator(".seg.st-invalid").count() == 1
    )
    flight = page.locator(".worker-block[data-worker='gpu-a']")
    assert "40%" in flight.inner_text() and "ETA" in flight.inner_text()
    # the picture is shown (and really loaded)
    img = page.locator(f"#top-designs a[data-row='{pictured.id}'] img")
    img.wait_for()
    page.wait_for_function(
        "img => img.complete && img.naturalWidth === 240", arg=img.element_handle()
    )
    # the invalid proposal and its error, as text; the LLM cost
    invalid = page.locator("#invalid").inner_text()
    assert "invalid" in invalid and "<img src=x" in invalid
    assert page.locator("#cost-total").inner_text() == "$0.0375"
    llm = page.locator(".llm-table tbody tr").inner_text()  # per generation, from the call log
    assert "gpt-4o" in llm and "$0.0375" in llm and "3,000" in llm
    assert "Generation 1" in page.locator("#fewshots").inner_text()
    page.screenshot(path=str(artifacts / "run_page_live.png"), full_page=True)

    # the workers page, in another tab, shows the same evaluation
    wpage, _ = open_page("/workers")
    wpage.wait_for_selector("#workers-table table")
    row = wpage.locator("#workers-table tbody tr", has_text="gpu-a").inner_text()
    assert "gpu.gpu-a" in row and "1 / 2" in row and "40%" in row and "NVIDIA H100" in row
    wait_text(wpage, "#poll-status", "every 2 s")
    wpage.screenshot(path=str(artifacts / "workers_page.png"), full_page=True)
    wpage.close()

    # generation 1 finishes while the page is open: the page moves to generation 2
    nxt = bench.complete(second, bench.claim(second))  # the same claim again: its payload
    gen2 = [t for t in nxt if isinstance(t, outbox.GenerateTask)]
    assert len(gen2) == 3
    evals2 = []
    for t in gen2:
        evals2 += bench.generate(t)
    wait_text(page, "#run-generation", "generation 2 / 2", timeout=6000)
    page.wait_for_selector(".gen-row[data-generation='2']")
    assert page.locator("#fitness-svg circle").count() == 3  # best, max, mean of generation 1
    assert page.locator("#generation-stats tbody tr").count() == 1

    # the run completes: final state, then no more requests for this run
    bench.drive(evals2)
    page.wait_for_selector("#run-status[data-status=completed]", timeout=6000)
    page.wait_for_selector("#poll-status[data-state=stopped]")
    with coordinator.sessions() as s:
        run = s.get(Run, run_id)
        best, best_row = run.best_fitness, run.best_design
    assert page.locator("#run-best").inner_text() == f"{best:.3f}"
    assert page.locator("#run-best a").get_attribute("href") == f"/designs/{best_row}"
    assert page.locator("#fitness-svg circle").count() == 6
    assert page.locator("#generation-stats tbody tr").count() == 2
    headers = page.locator("#generation-stats thead th").all_inner_texts()
    assert headers[4:6] == ["evaluated", "of them re-measured"]  # none here: elite_draws is 1
    assert page.locator("#generation-stats tbody tr").first.locator("td").nth(5).inner_text() == "0"
    assert "3 / 3 designs done" in page.locator(".gen-row[data-generation='2']").inner_text()
    assert "polling stopped" in page.locator("#poll-status").inner_text()
    stopped_at = time.monotonic()
    page.wait_for_timeout(5000)  # 2.5 polling intervals
    late = watch.paths(f"/v1/runs/{run_id}", since=stopped_at)
    assert late == [], late
    assert watch.paths(f"/v1/runs/{run_id}/generations"), "the page polled the API"

    assert page.evaluate("window.__xss") is None
    assert watch.external == [] and watch.errors == [], (watch.external, watch.errors)
    shot = artifacts / "run_page.png"
    page.screenshot(path=str(shot), full_page=True)
    print(f"\nrun page screenshot: {shot}")
    assert time.monotonic() - t0 < 60


def test_design_page_shows_picture_text_prompt_curves_and_lineage(
    coordinator, open_page, artifacts
):
    bench = coordinator.bench
    bench.worker("gpu-a", slots=4)
    run_id, tasks = bench.start(run_config(generations=2, population=3))
    evals = []
    for t in tasks:
        evals += bench.generate(t, tamper)
    rest = []
    for i, t in enumerate(evals):
        extra = (
            {"training_curve": TRAINING, "rollouts": ROLLOUTS, "config": EVAL_CONFIG}
            if i == 0
            else None
        )
        if i == 0:
            extra["picture_b64"] = picture_b64()
        if i == 1:
            extra = {"rollouts": DIVE, "config": EVAL_CONFIG}
        rest += bench.evaluate(t, extra)
    bench.drive(rest)
    with coordinator.sessions() as s:
        rows = s.scalars(
            select(DesignRow).where(DesignRow.run_id == run_id).order_by(DesignRow.id)
        ).all()
        pictured = next(r for r in rows if r.picture is not None)
        row = s.get(DesignRow, pictured.id)
        row.video = b"\x00\x00\x00\x18ftypmp42"  # not playable, but present
        s.commit()
        child = next(r for r in rows if r.generation == 2)
        dive_row = s.get(Evaluation, evals[1].evaluation).design_row
        evaluated_ids = {
            r.design_id: r.id for r in rows if r.generation == 1 and r.status == "evaluated"
        }

    page, watch = open_page(f"/designs/{pictured.id}")
    page.wait_for_selector("#design-picture")
    page.wait_for_function("() => { const i = document.querySelector('#design-picture'); return i.complete && i.naturalWidth > 0; }")  # fmt: skip
    assert (
        page.locator("#design-video").get_attribute("src") == f"/v1/designs/{pictured.id}/video.mp4"
    )
    assert page.locator("#design-reasoning").inner_text() == f"Longer legs. {XSS}"
    assert "make_robot" in page.locator(".design-text").inner_text()
    xml = page.locator("#xml-link")
    assert xml.get_attribute("href") == f"/v1/designs/{pictured.id}/robot.xml"
    got = page.request.get(coordinator.url + xml.get_attribute("href"))
    assert got.ok and b"<mujoco" in got.body()
    assert page.locator("#training-svg polyline").count() == 1
    assert page.locator("#training-svg circle").count() == len(TRAINING)
    assert page.locator("#rollouts-svg rect").count() == len(ROLLOUTS["averages"])
    assert page.locator("table.rollouts tbody tr").count() == len(ROLLOUTS["averages"])
    # how many rollouts ran the whole episode; no fall warning for this one
    assert (
        page.locator("#rollout-lengths").inner_text()
        == "3 of 4 rollouts ran the whole episode (500 steps)."
    )
    assert page.locator("#fall-note").count() == 0
    prompt = page.locator("#prompt")
    assert "Improve <these> designs & explain </pre> why." in prompt.inner_text()
    assert "not polling" in page.locator("#poll-status").inner_text()
    page.screenshot(path=str(artifacts / "design_page.png"), full_page=True)

    # a design whose rollouts mostly ended in a fall is called out
    page.goto(f"{coordinator.url}/designs/{dive_row}")
    page.wait_for_selector("#rollout-lengths")
    assert (
        page.locator("#rollout-lengths").inner_text()
        == "1 of 4 rollouts ran the whole episode (500 steps)."
    )
    assert "speed of a fall" in page.locator("#fall-note").inner_text()

    # a generation-2 design links its few-shot parents (generation-1 designs)
    page.goto(f"{coordinator.url}/designs/{child.id}")
    page.wait_for_selector("#lineage .parent")
    links = page.locator("#lineage .parent h4 a")
    assert links.count() >= 1
    hrefs = {links.nth(i).get_attribute("href") for i in range(links.count())}
    assert hrefs <= {f"/designs/{i}" for i in evaluated_ids.values()}, hrefs
    links.first.click()
    page.wait_for_url(f"{coordinator.url}/designs/*")
    page.wait_for_selector("#design-fitness")
    assert page.evaluate("window.__xss") is None
    assert watch.external == [] and watch.errors == [], (watch.external, watch.errors)


def test_experiment_curve_and_runs_page_with_the_start_form(coordinator, open_page, artifacts):
    bench = coordinator.bench
    bench.worker("gpu-a", slots=4)
    ids = []
    for seed in range(3):
        run_id, tasks = bench.start(run_config(experiment="flat-seeds", seed=seed, generations=3, population=3))  # fmt: skip
        bench.drive(tasks)
        ids.append(run_id)

    # the JSON helper: the mean of the runs' best-so-far with a 95% t-interval
    data = httpx.get(f"{coordinator.url}/dashboard/api/experiments/flat-seeds").json()
    assert [r["id"] for r in data["runs"]] == ids
    last = data["curve"][-1]
    bests = [r["best_so_far"][-1][1] for r in data["runs"]]
    mean = sum(bests) / 3
    sd = math.sqrt(sum((b - mean) ** 2 for b in bests) / 2)
    assert last["generation"] == 3 and last["n"] == 3
    assert math.isclose(last["mean"], mean) and math.isclose(last["hi"] - mean, 4.302652729 * sd / math.sqrt(3), rel_tol=1e-8)  # fmt: skip
    for r in data["runs"]:
        values = [v for _, v in r["best_so_far"]]
        assert values == sorted(values)  # best so far never decreases

    page, watch = open_page(f"/runs/{ids[0]}")
    page.wait_for_selector("#experiment-svg")
    assert page.locator("#experiment").is_visible()
    assert page.locator("#experiment-svg polygon.band").count() == 1
    assert page.locator("#experiment tbody tr").count() == 3
    page.wait_for_selector("#poll-status[data-state=stopped]")
    page.locator("#experiment").screenshot(path=str(artifacts / "experiment.png"))

    # the runs page lists every run; the form starts one with the pasted token
    page.goto(coordinator.url + "/")
    page.wait_for_selector("#runs-table tbody tr")
    assert page.locator("#runs-table tbody tr").count() == 3
    first = page.locator("#runs-table tbody tr", has_text=ids[0][:12]).inner_text()
    assert (
        "completed" in first and "3 / 3" in first and "flat-seeds" in first and "mutation" in first
    )
    form = page.locator("#run-form")
    form.wait_for()
    form.locator("[name=token]").fill("wrong-token")
    form.locator("[name=generator]").select_option("mutation")
    form.locator("[name=evaluator]").select_option("synthetic")
    form.locator("[name=preset]").select_option("smoke")
    form.locator("[name=controller]").select_option("mppi")
    assert form.locator("[name=actuation]").input_value() == "position"  # the default
    form.locator("[name=actuation]").select_option("torque")
    form.locator("[name=generations]").fill("2")
    form.locator("[name=population]").fill("2")
    form.locator("button[type=submit]").click()
    wait_text(page, "#form-result", "401")
    assert coordinator.recorder.sent == []
    form.locator("[name=token]").fill("dev-api-token")
    form.locator("[name=name]").fill("from-the-form")
    form.locator("button[type=submit]").click()
    wait_text(page, "#form-result", "Started 1 run")
    assert len(coordinator.recorder.sent) == 2  # its two generate tasks
    page.wait_for_selector("#runs-table tbody tr >> text=from-the-form", timeout=8000)
    made = [r for r in httpx.get(f"{coordinator.url}/v1/runs").json()["items"]
            if r["name"] == "from-the-form"]  # fmt: skip
    config = httpx.get(f"{coordinator.url}/v1/runs/{made[0]['id']}").json()["config"]
    assert config["sim_overrides"] == {"actuation": "torque"}  # the form's joints
    page.screenshot(path=str(artifacts / "runs_page.png"), full_page=True)
    errors = [e for e in watch.errors if "401 (Unauthorized)" not in e]  # the wrong token
    assert watch.external == [] and errors == [], (watch.external, errors)


def test_pages_are_plain_shells_and_static_files_are_whitelisted(coordinator):
    r = httpx.get(f"{coordinator.url}/runs/%22%3E%3Cimg%20src=x%20onerror=alert(1)%3E")
    assert r.status_code == 200 and "<img src=x" not in r.text and "&lt;img src=x" in r.text
    assert "default-src 'self'" in r.headers["content-security-policy"]
    for path in ("/", "/workers", "/designs/1"):
        assert httpx.get(coordinator.url + path).status_code == 200
    assert httpx.get(f"{coordinator.url}/static/dashboard.js").headers["content-type"].startswith("text/javascript")  # fmt: skip
    assert httpx.get(f"{coordinator.url}/static/..%2Fdashboard.py").status_code == 404
    assert httpx.get(f"{coordinator.url}/static/nope.js").status_code == 404
    assert png()[:8] == b"\x89PNG\r\n\x1a\n"


def test_top_designs_are_carded_at_the_mean_of_their_evaluations(coordinator, open_page):
    """With elite_draws 2 each member of Q is drawn again: the lucky design whose re-measure
    undoes its first draw falls below a design whose two draws agree, and both cards say
    how many evaluations their fitness is the mean of."""
    bench = coordinator.bench
    bench.worker("gpu-a", slots=4)
    config = run_config(name="draws", generations=2, population=3, k=2, elite_draws=2)
    run_id, pending = bench.start(config)
    # generation 1 by slot; generation 2's slots 0 and 1 re-measure Q (slot 0: the best)
    planned = {(1, 0): 1.0, (1, 1): 0.5, (1, 2): 0.2, (2, 0): 0.0, (2, 1): 0.9, (2, 2): 0.6}

    def slot_of(task) -> tuple[int, int]:
        with coordinator.sessions() as s:
            row = s.get(DesignRow, s.get(Evaluation, task.evaluation).design_row)
            return row.generation, row.slot

    while pending:
        t = pending.pop(0)
        if isinstance(t, outbox.GenerateTask):
            pending += bench.generate(t)
        elif isinstance(t, outbox.EvaluateTask):
            pending += bench.evaluate(t, {"fitness": planned[slot_of(t)]})
    with coordinator.sessions() as s:
        rows = s.scalars(select(DesignRow).where(DesignRow.run_id == run_id).order_by(DesignRow.id)).all()  # fmt: skip
        got = {(r.generation, r.slot): (r.design_id, r.fitness) for r in rows}
        assert s.get(Run, run_id).status == "completed"
    assert {k: f for k, (_, f) in got.items()} == planned  # every slot evaluated once
    assert got[2, 0][0] == got[1, 0][0] and got[2, 1][0] == got[1, 1][0]  # the re-measures
    assert len({got[k][0] for k in [(1, 0), (1, 1), (1, 2), (2, 2)]}) == 4

    page, watch = open_page(f"/runs/{run_id}")
    page.wait_for_selector("#poll-status[data-state=stopped]")
    cards = page.locator("#top-designs .design-card")
    assert cards.locator("strong").all_inner_texts() == [
        "#1 · fitness 0.700 (mean of 2)",
        "#2 · fitness 0.600",
        "#3 · fitness 0.500 (mean of 2)",
        "#4 · fitness 0.200",
    ]
    # each card links its design's first row (generation 1 for the two drawn twice)
    rows_by_key = {(r.generation, r.slot): r.id for r in rows}
    hrefs = [cards.nth(i).get_attribute("data-row") for i in range(4)]
    assert hrefs == [str(rows_by_key[k]) for k in [(1, 1), (2, 2), (1, 0), (1, 2)]]
    remeasured = page.locator("#generation-stats tbody tr").nth(1).locator("td").nth(5)
    assert remeasured.inner_text() == "2"
    assert watch.external == [] and watch.errors == [], (watch.external, watch.errors)


READ_TOKEN = "dashboard-read-token-0123456789"


@pytest.mark.parametrize(
    "coordinator_env", [{"ROBOMORPH_READ_ACCESS": "token", "ROBOMORPH_READ_TOKEN": READ_TOKEN}]
)
def test_with_token_read_access_the_dashboard_asks_once_and_sends_it_everywhere(
    coordinator, open_page, artifacts
):
    bench = coordinator.bench
    bench.worker("gpu-a", slots=4)
    run_id, tasks = bench.start(run_config(name="guarded", generations=2, population=3))
    evals = [e for t in tasks for e in bench.generate(t)]
    rest = []
    for i, t in enumerate(evals):
        rest += bench.evaluate(t, {"picture_b64": picture_b64()} if i == 0 else None)
    bench.drive(rest)
    with coordinator.sessions() as s:
        pictured = next(r for r in s.scalars(select(DesignRow).where(DesignRow.run_id == run_id)) if r.picture is not None)  # fmt: skip
    assert httpx.get(f"{coordinator.url}/v1/runs").status_code == 401  # the API itself is closed

    page, watch = open_page("/")
    sent: list[tuple[str, str | None]] = []  # (path, Authorization) of every data request
    page.on("request", lambda r: sent.append((r.url.removeprefix(coordinator.url), r.headers.get("authorization"))) if r.url.removeprefix(coordinator.url).startswith(("/v1/", "/dashboard/api/")) else None)  # fmt: skip
    # the first 401 asks for a token; a wrong one is refused and asked for again
    page.wait_for_selector("#token-form")
    assert page.locator("#token-form").count() == 1  # one form for both requests that failed
    page.screenshot(path=str(artifacts / "token_form.png"))
    page.fill("#read-token", "wrong-token")
    page.click("#token-form button[type=submit]")
    wait_text(page, "#token-form", "refused")
    page.fill("#read-token", READ_TOKEN)
    page.click("#token-form button[type=submit]")
    page.wait_for_selector("#runs-table tbody tr >> text=guarded")
    page.wait_for_selector("#run-form")  # the form's options came too
    given = len(sent)

    # another page of the tab: no question, the kept token goes with every request
    page.click("#runs-table a.run-link")
    page.wait_for_selector("#top-designs .design-card img")
    page.wait_for_selector("#poll-status[data-state=stopped]")
    page.goto(f"{coordinator.url}/designs/{pictured.id}")
    page.wait_for_function("() => { const i = document.querySelector('#design-picture'); return i && i.complete && i.naturalWidth > 0; }")  # fmt: skip
    assert page.locator("#token-form").count() == 0
    picture = page.locator("#design-picture")
    assert picture.get_attribute("src").startswith("blob:")
    assert picture.get_attribute("data-src") == f"/v1/designs/{pictured.id}/picture.png"
    with page.expect_download() as info:
        page.click("#xml-link")
    assert b"<mujoco" in Path(info.value.path()).read_bytes()
    after = sent[given:]
    assert after and all(auth == f"Bearer {READ_TOKEN}" for _, auth in after), after
    assert any(p.endswith("/picture.png") for p, _ in after) and any(p.endswith("/robot.xml") for p, _ in after)  # fmt: skip
    page.screenshot(path=str(artifacts / "design_page_token.png"), full_page=True)

    # the run form takes the API token and keeps it for the page's reads as well
    page.goto(coordinator.url + "/")
    form = page.locator("#run-form")
    form.wait_for()
    assert form.locator("[name=token]").input_value() == READ_TOKEN  # the kept token, offered
    form.locator("[name=token]").fill("dev-api-token")
    for name, value in (("generator", "mutation"), ("evaluator", "synthetic"), ("preset", "smoke"), ("controller", "mppi")):  # fmt: skip
        form.locator(f"[name={name}]").select_option(value)
    assert form.locator("[name=llm_endpoint]").input_value() == "openai"
    form.locator("[name=name]").fill("from-a-guarded-form")
    form.locator("button[type=submit]").click()
    wait_text(page, "#form-result", "Started 1 run")
    page.wait_for_selector("#runs-table tbody tr >> text=from-a-guarded-form", timeout=8000)
    assert page.evaluate("sessionStorage.getItem('robomorph.token')") == "dev-api-token"
    errors = [e for e in watch.errors if "401 (Unauthorized)" not in e]  # before the token
    assert watch.external == [] and errors == [], (watch.external, errors)
