"""The host a benchmark ran on, beside the accelerator: XLA compiles on the CPUs, so
the same card on another host can give other compile times."""

from __future__ import annotations

import os

from shared.sim.host import cpu_count, cpu_isa, cpu_model


def host_info() -> dict:
    return {"cpu": cpu_model(), "isa": cpu_isa(), "cpus": cpu_count(),
            "load_1m": round(os.getloadavg()[0], 2)}  # fmt: skip
