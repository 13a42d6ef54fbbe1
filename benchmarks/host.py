"""The host a benchmark ran on, beside the accelerator: XLA compiles on the CPUs, so
the same card on another host can give other compile times."""

from __future__ import annotations

import os
from pathlib import Path


def host_info() -> dict:
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": model or "unknown", "cpus": cpus, "load_1m": round(os.getloadavg()[0], 2)}
