"""Progress display for `robomorph run`: designs and generations with rates and time left."""

from __future__ import annotations

import sys
import threading

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


class RunProgress:
    def __init__(self, *, generations: int, population: int, runs: int) -> None:
        self._console = Console(stderr=True)
        self._progress = Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TimeRemainingColumn(),
            console=self._console, disable=not sys.stderr.isatty(), transient=False,
        )  # fmt: skip
        total = generations * population * runs
        self._designs = self._progress.add_task("designs", total=total, info="")
        self._gens = self._progress.add_task("generations", total=generations * runs, info="")
        self._lock = threading.Lock()
        self._best: float | None = None
        self._quiet = not sys.stderr.isatty()
        self._done = 0
        self._total = total

    def __enter__(self) -> RunProgress:
        self._progress.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self._progress.__exit__(*exc)

    def event(self, e) -> None:
        with self._lock:
            if e.kind == "proposal" and not e.data.get("valid"):
                self._advance()
            elif e.kind == "evaluation":
                f = e.data.get("fitness")
                if f is not None and (self._best is None or f > self._best):
                    self._best = f
                self._advance()
            elif e.kind == "generation":
                self._progress.advance(self._gens)
                if self._quiet:  # the run's best (Q's, a mean where designs were drawn again)
                    best = e.data.get("best_fitness", self._best)
                    print(
                        f"generation {e.data['generation']} done; best so far {best}",
                        file=sys.stderr,
                        flush=True,
                    )
            elif e.kind == "progress" and "env_steps" in e.data:
                self._progress.update(
                    self._designs,
                    info=f"steps {e.data.get('env_steps')}/{e.data.get('total_env_steps')}",
                )

    def _advance(self) -> None:
        self._done += 1
        best = "-" if self._best is None else f"{self._best:.4f}"
        self._progress.update(self._designs, advance=1, info=f"best {best}")
