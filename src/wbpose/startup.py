"""Where a command's time goes before its work starts.

On a fresh GPU host most of the wait before a training's first iteration is not training:
Warp compiles the kernel modules that mujoco_warp and wbpose launch (once per Warp version and
kernel source, kept in Warp's kernel cache), the reset states of every terrain cell settle (once
per robot, terrain and settings, kept in wbpose's cache, ``wbpose.envs.initial_states``), and the
env step and the PPO update are captured as CUDA graphs. Most of mujoco_warp's modules are made
by its step functions for the model at hand; ``wbpose.sim.precompile`` finds them by a dry run
of the step and compiles them side by side on the host's cores before it runs, and
``python -m wbpose.tools.cache`` copies both caches to another host.

``StartupClock`` times named phases, counts the kernel modules compiled against those loaded
from the cache, and gives one line and a JSON record of them (train.py prints the line when its
first iteration ends and writes the record to ``<run>/startup.json``). Library code times its
own phases with ``timed(name)`` without knowing whether a clock runs.
"""

from __future__ import annotations

import contextlib
import os
import re
import time
from pathlib import Path

_PHASES: dict[str, float] = {}
"""Seconds per phase timed by ``timed`` in this process, summed over repeats."""


def process_age_s() -> float | None:
    """Seconds since this process started (Linux' /proc), None where that cannot be read."""
    try:
        start_ticks = float(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError, AttributeError):
        return None


@contextlib.contextmanager
def timed(name: str):
    """Adds the block's wall time to phase ``name``; yields a dict whose ``"seconds"`` holds that
    time once the block has ended (for the caller's own message)."""
    start, took = time.perf_counter(), {"seconds": 0.0}
    try:
        yield took
    finally:
        took["seconds"] = time.perf_counter() - start
        _PHASES[name] = _PHASES.get(name, 0.0) + took["seconds"]


def kernel_cache_dir() -> Path | None:
    """Warp's kernel cache of this Warp version (initialising Warp), None without one."""
    import warp as wp

    wp.init()
    folder = getattr(wp.config, "kernel_cache_dir", None)
    return Path(folder) if folder else None


def _cache_entries(folder: Path | None) -> set[str]:
    if folder is None or not folder.is_dir():
        return set()
    return {p.name for p in folder.iterdir() if p.is_dir()}


def _module_names(entries: set[str]) -> set[str]:
    """Warp names a cache entry ``wp_<module>_<hash>``, and a module built for two block sizes (or
    two devices) has an entry for each: its name alone counts it once, as the loaded count does."""
    return {_HASHED.sub("", e) for e in entries}


_HASHED = re.compile(r"_[0-9a-f]{7}$")  # a module with Warp's strip_hash option has no hash to drop


def loaded_module_count() -> int | None:
    """Warp modules loaded on some device in this process (None where Warp does not say)."""
    try:
        from warp._src import context
    except ImportError:
        return None
    modules = getattr(context, "user_modules", None)
    if not isinstance(modules, dict):
        return None
    return sum(1 for m in modules.values() if getattr(m, "execs", None))


class StartupClock:
    """The phases of a command up to ``stop()``: made where the expensive work begins."""

    def __init__(self):
        self._t0 = time.perf_counter()
        age = process_age_s()
        self.before_s = age if age is not None else 0.0
        """The process's age at the clock's start: interpreter, imports, argument checks."""
        self.cache = kernel_cache_dir()
        self._entries = _cache_entries(self.cache)
        self._loaded = loaded_module_count() or 0
        self._marks: list[tuple[str, float]] = []
        self.record: dict | None = None

    def mark(self, name: str) -> None:
        """Ends phase ``name`` now (phases between marks follow one another)."""
        self._marks.append((name, time.perf_counter() - self._t0))

    def stop(self) -> dict:
        """The record: seconds since the process started, per phase (marked, then timed), and
        the kernel modules compiled (new in the cache, each module once) and loaded; the first
        call's, kept."""
        if self.record is not None:
            return self.record
        total = time.perf_counter() - self._t0
        phases, last = {"imports": round(self.before_s, 2)}, 0.0
        for name, at in self._marks:
            phases[name] = round(at - last, 2)
            last = at
        loaded = loaded_module_count()
        compiled = len(_module_names(_cache_entries(self.cache) - self._entries))
        self.record = {
            "seconds": round(self.before_s + total, 2),
            "phases": phases,
            "within": {k: round(v, 2) for k, v in _PHASES.items()},
            "kernel_modules": {"compiled": compiled,
                               "loaded": None if loaded is None else loaded - self._loaded,
                               "cache": str(self.cache) if self.cache else None},
        }
        return self.record

    def line(self) -> str:
        r = self.stop()
        parts = ", ".join(f"{k} {v:.0f} s" for k, v in r["phases"].items())
        within = "".join(f"; {k} {v:.0f} s" for k, v in r["within"].items())
        mods = r["kernel_modules"]
        loaded = "" if mods["loaded"] is None else f" of {mods['loaded']} loaded"
        return (f"startup: {r['seconds']:.0f} s to the first iteration's end ({parts}{within}); "
                f"{mods['compiled']} kernel modules compiled{loaded}, cache {mods['cache']}")
