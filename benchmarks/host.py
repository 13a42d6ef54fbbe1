"""The host a benchmark ran on, beside the accelerator: XLA compiles on the CPUs, so
the same card on another host can give other compile times."""

from __future__ import annotations

import argparse
import os
import sys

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
