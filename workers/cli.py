"""`robomorph worker generate` and `robomorph worker gpu --device N [--slots S] [--batch B]
[--batch-fit] [--compile-ahead]`."""

from __future__ import annotations

import logging
import os
import socket
import threading
from typing import Annotated, Literal

import typer

from robomorph.shared.cli import DETERMINISTIC_HELP
from robomorph.shared.cli.options import field_option, model_field
from robomorph.shared.runconfig import Batch, BatchFit, CompileAhead, Slots

log = logging.getLogger(__name__)


# A generate worker's tasks wait on the LLM (I/O, ~10 s a call at the paper's model), so
# it runs them in threads, a whole paper generation (32 proposals) at once by default; a
# run's own window (`proposals_in_flight`) bounds what the coordinator sends of it.
GENERATE_CONCURRENCY = 32
Pool = Literal["threads", "prefork"]


def _run_celery(
    *, queue: str, name: str, kind: str, slots: int, concurrency: int, device: str | None,
    pool: Pool = "prefork", batch: int = 1, batch_fit: bool = False,
    compile_ahead: bool = False,
) -> None:  # fmt: skip
    os.environ["ROBOMORPH_QUEUES"] = queue
    os.environ["ROBOMORPH_WORKER_NAME"] = name
    from robomorph.workers.runtime import BATCH_ENV, BATCH_FIT_ENV, COMPILE_AHEAD_ENV, SLOTS_ENV

    # read by the pool children's evaluate tasks
    os.environ[BATCH_ENV] = str(batch)
    os.environ[BATCH_FIT_ENV] = "1" if batch_fit else "0"
    os.environ[COMPILE_AHEAD_ENV] = "1" if compile_ahead else "0"
    os.environ[SLOTS_ENV] = str(slots)
    from celery import signals

    from robomorph.shared.settings import get_settings
    from robomorph.workers import runtime
    from robomorph.workers.celery_app import app

    settings = get_settings()
    client = runtime.client()
    typer.echo(
        f"registering {kind} worker {name} (queue {queue}, {slots} slot(s)"
        f"{f', batches of up to {batch}' if batch > 1 else ''}"
        f"{', sized by memory' if batch > 1 and batch_fit else ''}"
        f"{', compiling ahead' if batch > 1 and compile_ahead else ''}) with "
        f"{settings.coordinator_url}",
        err=True,
    )
    client.register(name=name, kind=kind, slots=slots, host=socket.gethostname(), device=device)
    stop = threading.Event()
    draining = threading.Event()

    def beat() -> None:
        while not stop.wait(settings.heartbeat_s):
            try:
                client.worker_heartbeat(name, draining=draining.is_set())
            except Exception as exc:
                log.warning("worker heartbeat failed: %s", exc)

    @signals.worker_shutting_down.connect
    def _draining(**_kw) -> None:  # SIGTERM: finish (or hand back) what runs, take nothing new
        draining.set()
        try:
            client.worker_heartbeat(name, draining=True)
        except Exception:
            pass

    threading.Thread(target=beat, name="worker-heartbeat", daemon=True).start()
    argv = [
        "worker", "-Q", queue, "-n", name, "-c", str(concurrency), "-P", pool,
        "--without-mingle", "--without-gossip", "-E", "-l", "INFO",
    ]  # fmt: skip
    if pool == "prefork":
        # Celery enforces time limits only where it can kill a child process; in a thread
        # pool a generate task is bounded by its LLM client's timeouts and retries
        # (`robomorph.shared.llm.max_call_seconds`), and the sweeper resends it after
        # ROBOMORPH_GENERATE_LIMIT_S.
        argv += [
            "--soft-time-limit", str(settings.eval_soft_time_limit_s if kind == "gpu" else settings.generate_time_limit_s - 30),
            "--time-limit", str(settings.eval_time_limit_s if kind == "gpu" else settings.generate_time_limit_s),
        ]  # fmt: skip
    try:
        app.worker_main(argv=argv)
    finally:
        stop.set()
        try:
            client.deregister(name)
        except Exception:
            pass


def register(app: typer.Typer) -> None:
    worker = typer.Typer(
        help="Start a worker process (Celery) that serves a coordinator.", no_args_is_help=True
    )
    app.add_typer(worker, name="worker")

    @worker.command("generate")
    def generate(
        concurrency: Annotated[  # registered as the worker's slots
            int, field_option(model_field(Slots), help="Parallel generate tasks (LLM calls).")
        ] = GENERATE_CONCURRENCY,
        pool: Annotated[
            Pool,
            typer.Option(
                help="Celery pool: threads (LLM calls are I/O; one process) or prefork "
                "(a process a task, with Celery's time limits)."
            ),
        ] = "threads",
        name: Annotated[
            str | None, typer.Option(help="Worker name (default generate@HOST).")
        ] = None,
    ) -> None:
        """Design generation: LLM, mutation and random generators (queue `generate`)."""
        # what a generate task runs, loaded before the first one (threads share it, prefork
        # children inherit it): a fresh worker's first generation waits on no imports
        import robomorph.shared.coordination.generation  # noqa: F401
        from robomorph.shared.queues import GENERATE_QUEUE

        try:
            import mujoco  # noqa: F401  (the proposal's compile check)
        except ImportError:
            pass
        name = name or f"generate@{socket.gethostname()}"
        _run_celery(
            queue=GENERATE_QUEUE,
            name=name,
            kind="generate",
            slots=concurrency,
            concurrency=concurrency,
            device=None,
            pool=pool,
        )

    @worker.command("gpu")
    def gpu(
        device: Annotated[
            int, typer.Option(min=0, max=255, help="GPU index to pin this worker to.")
        ] = 0,
        slots: Annotated[
            int | None,
            field_option(
                model_field(Slots),
                machine_default="slots",
                help=f"{model_field(Slots).description} On this GPU, or on the CPU where "
                "the evaluators' JAX sees none.",
            ),
        ] = None,
        batch: Annotated[
            int,
            field_option(
                model_field(Batch),
                help=f"{model_field(Batch).description} A slot that claims a SAC design "
                "claims up to this many minus one more queued ones of its topology and "
                "settings from the coordinator, and trains them in one program; each "
                "keeps its own lease, heartbeats and result.",
            ),
        ] = model_field(Batch).default,
        batch_fit: Annotated[
            bool,
            field_option(
                model_field(BatchFit),
                help=f"{model_field(BatchFit).description} The evaluator compiles the "
                "topology's programs at B = 2 to measure them unless it holds them "
                "(from a compile ahead, or an earlier batch).",
            ),
        ] = model_field(BatchFit).default,
        compile_ahead: Annotated[
            bool,
            field_option(
                model_field(CompileAhead),
                help=f"{model_field(CompileAhead).description} Slot i compiles the i-th "
                "next topology's; a compile that fails is logged, never a training's "
                "failure.",
            ),
        ] = model_field(CompileAhead).default,
        name: Annotated[
            str | None,
            typer.Option(help="Worker name (default gpuN@HOST); its queue is gpu.<name>."),
        ] = None,
        deterministic: Annotated[bool, typer.Option(help=DETERMINISTIC_HELP)] = False,
    ) -> None:
        """Evaluation on one GPU (or the CPU where there is none): queue `gpu.<name>`."""
        from robomorph.shared.queues import gpu_queue

        if deterministic:  # the evaluator processes inherit XLA_FLAGS
            from robomorph.shared.sim import deterministic_gpu_ops

            deterministic_gpu_ops()

        # pin before anything could initialise CUDA; the evaluator processes inherit it
        os.environ["CUDA_VISIBLE_DEVICES"] = str(device)
        os.environ.setdefault("CUDA_DEVICE_ORDER", "PCI_BUS_ID")
        if slots is None:
            from robomorph.shared.runconfig import default_machine_options
            from robomorph.shared.sim import gpu_in_a_child

            gpu = gpu_in_a_child()
            slots = default_machine_options(gpu=gpu)["slots"]
            typer.echo(
                f"{slots} slot(s): the evaluators' JAX "
                f"{'sees a GPU' if gpu else 'sees no GPU (training on the CPU)'}; --slots sets it",
                err=True,
            )
        if slots > 1:
            os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
        name = name or f"gpu{device}@{socket.gethostname()}"
        _run_celery(
            queue=gpu_queue(name),
            name=name,
            kind="gpu",
            slots=slots,
            concurrency=slots,
            device=f"cuda:{device}",
            batch=batch,
            batch_fit=batch_fit,
            compile_ahead=compile_ahead,
        )

    @app.command("workers")
    def list_workers(
        url: Annotated[
            str | None, typer.Option(help="Coordinator URL (default $ROBOMORPH_COORDINATOR_URL).")
        ] = None,
    ) -> None:
        """List the workers a coordinator knows."""
        import httpx

        from robomorph.shared.settings import get_settings

        settings = get_settings()
        base = (url or settings.coordinator_url).rstrip("/")
        # the read (or API) token, never the worker token: that one cannot read the API
        headers = {"Authorization": f"Bearer {settings.read_credential}"}
        rows = (
            httpx.get(f"{base}/v1/workers", headers=headers, timeout=10).raise_for_status().json()
        )
        typer.echo(
            f"{'name':32} {'kind':8} {'status':9} {'slots':5} {'busy':4} {'heartbeat':>9}  queue"
        )
        for w in rows:
            typer.echo(
                f"{w['name']:32} {w['kind']:8} {w['status']:9} {w['slots']:5} {len(w['current_tasks']):4} "
                f"{w['heartbeat_age_s']:8.1f}s  {w['queue']}"
            )
