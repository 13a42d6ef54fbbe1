"""The machine an evaluation ran on, for its provenance (no JAX imported).

XLA compiles for the host CPU's instruction set, so one design, seed, configuration and
code version can train to a different fitness on another machine (docs/results.md,
"Reproducing a CPU run"); on a GPU the host's CPUs still do the compiling.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

# Best first: the widest vector extension XLA:CPU can compile for.
_ISA_FLAGS = ("avx512f", "avx2", "avx", "sse4_2")


@functools.cache
def _cpuinfo() -> tuple[str, ...]:
    """/proc/cpuinfo's lines, read once a process (every evaluation records the host)."""
    try:
        return tuple(Path("/proc/cpuinfo").read_text().splitlines())
    except OSError:
        return ()


def _field(lines: tuple[str, ...], name: str) -> str:
    for line in lines:
        if line.startswith(name):
            return line.split(":", 1)[1].strip()
    return ""


def cpu_model() -> str:
    """/proc/cpuinfo's model name, or "unknown"."""
    return _field(_cpuinfo(), "model name") or "unknown"


def cpu_isa() -> str:
    """The widest of AVX-512, AVX2, AVX, SSE4.2 the CPU has, or "unknown"."""
    flags = set(_field(_cpuinfo(), "flags").split())
    return next((f for f in _ISA_FLAGS if f in flags), "unknown")


def cpu_count() -> int:
    """CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def host_summary() -> str:
    """One line: model, instruction set and CPUs, e.g. "AMD EPYC (avx2, 2 CPUs)"."""
    return f"{cpu_model()} ({cpu_isa()}, {cpu_count()} CPUs)"
