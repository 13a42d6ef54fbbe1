"""Process-level JAX set-up and provenance: the persistent compilation cache, an XLA
compile-time meter, the device name and library versions.

This is the impure shell of the package: it reads one environment variable
(`ROBOMORPH_JAX_CACHE`) and changes JAX's global configuration.
"""

from __future__ import annotations

import gc
import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import metadata
from pathlib import Path

import jax

CACHE_ENV = "ROBOMORPH_JAX_CACHE"  # a directory, or "off"
DEFAULT_CACHE_DIR = Path.home() / ".cache" / "robomorph" / "jax"
# JAX records this around "compile, or load from the persistent cache" (pxla), and the
# cache-hit event inside it, on the same thread, just before.
_BACKEND_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
_CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"

_lock = threading.Lock()
_cache_dir: str | None = None
_compile_seconds = 0.0
_compile_by_program: dict[str, list] = {}  # jitted program name -> [seconds, compiles]
_loads_by_program: dict[str, list] = {}  # ... -> [seconds, executables loaded from the cache]
_ahead_by_program: dict[str, list] = {}  # ... -> [seconds, compiles] compiled ahead
_meter_installed = False
_hit = threading.local()
_ahead = threading.local()


def enable_compilation_cache(cache_dir: str | os.PathLike | None = None) -> str | None:
    """Turn on JAX's persistent compilation cache (every program, however small).

    `cache_dir` None means `$ROBOMORPH_JAX_CACHE`, else ~/.cache/robomorph/jax; "off"
    disables it. The first call in a process decides. Returns the directory in use.

    By default it only helps for an identical model (re-evaluations, retries): brax closes
    over the model, so its arrays are HLO constants and a new design misses (MJX_BRAX.md
    §3.3). With `SimConfig.model_in_state` a design of an already-seen topology loads
    most of its programs from it (`robomorph.shared.sim.env`, "Where the model lives").
    """
    global _cache_dir
    with _lock:
        if _cache_dir is not None:
            return _cache_dir or None
        chosen = str(cache_dir) if cache_dir is not None else os.environ.get(CACHE_ENV, "")
        if chosen.lower() == "off":
            _cache_dir = ""
            return None
        path = Path(chosen) if chosen else DEFAULT_CACHE_DIR
        path.mkdir(parents=True, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", str(path))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
        _cache_dir = str(path)
        return _cache_dir


def _on_event(event: str, **kwargs: object) -> None:
    if event == _CACHE_HIT_EVENT:
        _hit.pending = True


def _on_duration(event: str, duration: float, **kwargs: object) -> None:
    global _compile_seconds
    if event == _BACKEND_COMPILE_EVENT:
        loaded = getattr(_hit, "pending", False)
        _hit.pending = False
        if getattr(_ahead, "on", False):  # a compile ahead: no evaluation's compile time
            with _lock:
                entry = _ahead_by_program.setdefault(str(kwargs.get("fun_name", "?")), [0.0, 0])
                entry[0] += duration
                entry[1] += 1
            return
        with _lock:
            _compile_seconds += duration
            table = _loads_by_program if loaded else _compile_by_program
            entry = table.setdefault(str(kwargs.get("fun_name", "?")), [0.0, 0])
            entry[0] += duration
            entry[1] += 1


def compile_seconds() -> float:
    """Seconds this process spent getting XLA executables so far: compiling them, or
    loading them from the persistent cache (take differences)."""
    global _meter_installed
    with _lock:
        if not _meter_installed:
            jax.monitoring.register_event_listener(_on_event)
            jax.monitoring.register_event_duration_secs_listener(_on_duration)
            _meter_installed = True
        return _compile_seconds


def compile_by_program() -> dict[str, tuple[float, int]]:
    """Per jitted program name (e.g. `jit(generate_eval_unroll)`): XLA compile seconds
    and compiles in this process so far, counted from the first call of this or
    `compile_seconds` (take differences). Executables loaded from the persistent cache
    are not compiles: `cache_loads_by_program` counts those."""
    compile_seconds()  # installs the meter
    with _lock:
        return {name: (t, n) for name, (t, n) in _compile_by_program.items()}


def cache_loads_by_program() -> dict[str, tuple[float, int]]:
    """Per jitted program name: seconds and executables loaded from the persistent
    compilation cache instead of compiled (as `compile_by_program`)."""
    compile_seconds()
    with _lock:
        return {name: (t, n) for name, (t, n) in _loads_by_program.items()}


@contextmanager
def compiling_ahead() -> Iterator[None]:
    """Mark what this thread compiles (or loads from the persistent cache) inside the
    block as compiled ahead, for a training still to come: counted in
    `ahead_by_program`, never in `compile_seconds` or `compile_by_program`, so the
    evaluation that trains meanwhile on another thread reports only its own compiles."""
    compile_seconds()  # installs the meter
    _ahead.on = True
    try:
        yield
    finally:
        _ahead.on = False


def ahead_by_program() -> dict[str, tuple[float, int]]:
    """Per jitted program name: seconds and executables compiled or loaded ahead
    (`compiling_ahead`) in this process so far."""
    compile_seconds()
    with _lock:
        return {name: (t, n) for name, (t, n) in _ahead_by_program.items()}


def free_device_bytes(share: int = 1) -> int:
    """Bytes of device memory this process may still fill, as one of `share` processes
    on its device: on a GPU its allocator's limit over `share` less what this process
    holds (`Device.memory_stats`: with preallocation off every slot's process sees the
    whole card's limit and only its own use); on the CPU the host's available memory
    over `share`."""
    device = jax.devices()[0]
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and "bytes_limit" in stats:
        return max(0, int(stats["bytes_limit"]) // share - int(stats.get("bytes_in_use", 0)))
    return _host_available_bytes() // share


def _host_available_bytes() -> int:
    try:  # MemAvailable counts the page cache the kernel would give back
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def release_programs() -> None:
    """Drop every compiled program this process holds in memory (JAX's caches), and
    the objects that kept them.

    Each design compiles (or loads from the persistent cache) its own executables, and
    JAX keeps them all: in a process that evaluates design after design that grows by
    about 1,500–4,400 memory mappings a training on a CPU until the kernel's limit
    (`vm.max_map_count`, 65,530 by default) stops LLVM (`Unable to allocate section
    memory`): an embedded run at the `fast` preset on a CPU died so in its 15th training.
    The persistent cache keeps the programs for the next design of the same topology."""
    jax.clear_caches()
    gc.collect()


def device_name() -> str:
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", "") or d.platform
    return f"{d.platform}:{kind}" if kind != d.platform else d.platform


def versions() -> dict[str, str]:
    def v(dist: str, *fallbacks: str) -> str:
        for name in (dist, *fallbacks):  # mujoco 4 ships the module in mujoco-core
            try:
                return metadata.version(name)
            except metadata.PackageNotFoundError:
                continue
        return "missing"

    return {
        "mujoco": v("mujoco", "mujoco-core"),
        "mujoco_mjx": v("mujoco-mjx"),
        "brax": v("brax"),
        "jax": v("jax"),
        "jaxlib": v("jaxlib"),
        "flax": v("flax"),
        "optax": v("optax"),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }
