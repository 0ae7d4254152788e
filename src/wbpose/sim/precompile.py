"""Compile the kernel modules a Warp function will launch, on all the host's cores at once.

Warp compiles a module when one of its kernels first launches, one module after another, and
mujoco_warp makes most of its kernels for the model at hand inside its step functions: on a
fresh host the first physics step of a model waits for some sixty modules compiled in a row
(most of a cold start, ``wbpose.startup``). The modules a function needs are known only by
running its Python, so ``launched_modules(fn)`` runs it with every Warp launch recorded instead
of executed: the bodies of conditional graph nodes (``capture_while``, ``capture_if``) are
entered once, and copies and fills are skipped, so no array is written. ``compile_modules``
then hands them to Warp's parallel loader (``wp.force_load(..., max_workers=n)``), whose
compiler calls run outside the GIL. A module compiled this way is the one the launch would
have compiled, in Warp's kernel cache as usual; whatever a dry run misses is compiled at its
first launch as before, and a function whose dry run fails (one that reads a launch's result on
the host) warns and compiles that way too, so the result of a step never depends on this.
"""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Callable

import warp as wp


def default_workers() -> int:
    """One compile thread per CPU core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def _recording(found: dict):
    """Within the block Warp launches are recorded in ``found`` ({(id(module), block_dim):
    (module, block_dim)}) and not run; copies and fills do nothing."""

    def record(kernel, dim, block_dim) -> None:
        module = getattr(kernel, "module", None)
        # an empty launch (mujoco_warp's kernels for features the model lacks run on 0 threads)
        # loads nothing: Warp skips it
        empty = dim is not None and any(int(n) == 0 for n in (dim if isinstance(dim, (list, tuple)) else [dim]))
        if module is not None and not empty:
            found.setdefault((id(module), block_dim), (module, block_dim))

    def launch(kernel, dim=None, *args, block_dim=None, **kwargs):
        record(kernel, dim, block_dim)

    def launch_tiled(*args, **kwargs):
        kernel = args[0] if args else kwargs.get("kernel")
        dim = args[1] if len(args) > 1 else kwargs.get("dim")
        record(kernel, dim, kwargs.get("block_dim"))

    def enter(body, kwargs) -> None:
        if callable(body):  # a body given as an already captured graph launches nothing new
            body(**kwargs)

    def capture_while(condition, while_body, stream=None, **kwargs):
        enter(while_body, kwargs)

    def capture_if(condition, on_true=None, on_false=None, stream=None, **kwargs):
        enter(on_true, kwargs)
        enter(on_false, kwargs)

    def nothing(*args, **kwargs):
        return None

    patches = [(wp, "launch", launch), (wp, "launch_tiled", launch_tiled), (wp, "capture_while", capture_while),
               (wp, "capture_if", capture_if), (wp, "copy", nothing)]
    patches += [(wp.array, name, nothing) for name in ("zero_", "fill_", "assign") if hasattr(wp.array, name)]
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    try:
        for owner, name, new in patches:
            setattr(owner, name, new)
        yield found
    finally:
        for owner, name, old in saved:
            setattr(owner, name, old)


def launched_modules(fn: Callable[[], object]) -> list[tuple[object, int | None]]:
    """(module, block_dim) of every Warp launch ``fn`` makes, found by running it dry."""
    found: dict = {}
    with _recording(found):
        fn()
    return list(found.values())


def compile_modules(modules: list[tuple[object, int | None]], device: str, workers: int) -> int:
    """Load (compiling what the kernel cache lacks) ``modules`` on ``device`` with ``workers``
    threads; returns how many were given."""
    by_block: dict[int | None, list] = {}
    for module, block_dim in modules:
        by_block.setdefault(block_dim, []).append(module)
    for block_dim, group in by_block.items():
        wp.force_load(device=device, modules=group, block_dim=block_dim, max_workers=workers)
    return len(modules)


def precompile(fn: Callable[[], object], device: str, workers: int | None = None) -> int:
    """Compile the modules ``fn`` launches before it runs for real (``workers`` threads, default
    one per core; 0 or 1: nothing done, Warp compiles at each first launch). Returns the number
    of modules handed to Warp."""
    workers = default_workers() if workers is None else workers
    if workers <= 1:
        return 0
    try:
        with wp.ScopedDevice(device):
            modules = launched_modules(fn)
    except Exception as exc:  # noqa: BLE001 - a function the dry run cannot walk still runs, compiling as it goes
        warnings.warn(f"kernel modules not precompiled ({type(exc).__name__}: {exc}); Warp compiles them at "
                      "their first launch", RuntimeWarning, stacklevel=2)
        return 0
    return compile_modules(modules, device, workers)
