"""The host a benchmark ran on, beside the accelerator: XLA compiles on the CPUs, so
the same card on another host can give other compile times."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from robomorph.shared.sim.host import cpu_count, cpu_isa, cpu_model


def host_info() -> dict:
    return {"cpu": cpu_model(), "isa": cpu_isa(), "cpus": cpu_count(),
            "load_1m": round(os.getloadavg()[0], 2)}  # fmt: skip


def add_deterministic_option(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "--deterministic",
        action="store_true",
        help="XLA's deterministic GPU ops, as `robomorph worker gpu --deterministic` "
        "(repeatable trainings, ~15 %% slower); evaluator processes inherit it",
    )


def apply_deterministic_option(args: argparse.Namespace) -> None:
    """Before anything starts JAX: set the flag (the processes this one starts inherit
    XLA_FLAGS), or end with the one-line reason where XLA_FLAGS says otherwise."""
    if not args.deterministic:
        return
    from robomorph.shared.errors import RoboMorphError
    from robomorph.shared.sim import deterministic_gpu_ops

    try:
        deterministic_gpu_ops()
    except RoboMorphError as e:
        sys.exit(f"--deterministic: {e}")


class CardSampler:
    """The cards' utilisation every `interval` seconds while a measurement runs (`nvidia-smi
    -l`): `summary(skip_s)` gives the samples and, after the first `skip_s` seconds (the
    start-up's compiles), the mean and the share of samples at or above 85 %. Where there
    is no nvidia-smi it records nothing and `summary` returns None."""

    BUSY = 85  # % : the batched-training issue's "card busy" line

    def __init__(self, interval: int = 5) -> None:
        self.interval, self.proc, self.t0 = interval, None, 0.0

    def __enter__(self) -> CardSampler:
        self.out = tempfile.TemporaryFile(mode="w+")
        self.t0 = time.monotonic()
        try:
            self.proc = subprocess.Popen(
                ["nvidia-smi", "--query-gpu=index,utilization.gpu,memory.used",
                 "--format=csv,noheader,nounits", "-l", str(self.interval)],
                stdout=self.out, stderr=subprocess.DEVNULL)  # fmt: skip
        except OSError:
            self.proc = None
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is not None:
            self.proc.terminate()
            self.proc.wait(timeout=10)

    def summary(self, skip_s: float = 60.0) -> dict | None:
        if self.proc is None:
            return None
        self.out.seek(0)
        cards: dict[int, list[tuple[int, int]]] = {}
        for line in self.out.read().splitlines():
            try:
                index, util, mem = (int(v.strip()) for v in line.split(","))
            except ValueError:
                continue  # a line nvidia-smi cut short when it was stopped
            cards.setdefault(index, []).append((util, mem))
        out = {"interval_s": self.interval, "skip_s": skip_s, "cards": {}}
        for index, samples in cards.items():
            later = [u for u, _ in samples[int(skip_s // self.interval) :]]
            out["cards"][str(index)] = {
                "utilization_pct": [u for u, _ in samples],
                "memory_mib": [m for _, m in samples],
                "mean_pct_after_skip": round(sum(later) / len(later), 1) if later else None,
                "share_busy_after_skip": (
                    round(sum(u >= self.BUSY for u in later) / len(later), 3) if later else None
                ),
            }
        return out
