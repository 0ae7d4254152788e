"""Compile the kernel modules a Warp function will launch, on all the host's cores at once.

Warp compiles a module when one of its kernels first launches, one module after another, and
mujoco_warp makes most of its kernels for the model at hand inside its step functions: on a
fresh host the first physics step of a model waits for some sixty modules compiled in a row
(most of a cold start, ``wbpose.startup``). The modules a function needs are known only by
running its Python, so ``launched_modules(fn)`` runs it with every Warp launch recorded instead
of executed: the bodies of conditional graph nodes (``capture_while``, ``capture_if``) are
entered once, and copies, fills, graph launches and ``wp.utils``' native scans and sorts are
skipped, so no array is written. The occupancy query (``wp.get_suggested_block_size``), which
loads its kernel's module to answer, is answered with the default size on a first pass; on
CUDA a second pass asks it for real, once those modules are in. ``compile_modules``
then loads them on a pool of threads (``wp.force_load`` a module each), whose compiler calls
run outside the GIL. A module compiled this way is the one the launch would
have compiled, in Warp's kernel cache as usual; whatever a dry run misses is compiled at its
first launch as before, and a function whose dry run or parallel load fails (one that reads a
launch's result on the host) warns and compiles that way too, so the result of a step never
depends on this.
"""

from __future__ import annotations

import contextlib
import os
import threading
import warnings
from collections.abc import Callable

import warp as wp

from wbpose.startup import timed


def default_workers() -> int:
    """One compile thread per CPU core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


_LOCK = threading.Lock()
"""Dry runs patch Warp for the whole process: one at a time (any other thread's Warp work during
one would be dropped too; wbpose's own host threads step C MuJoCo, not Warp)."""

_DEFAULT_BLOCK_DIM = 256
"""What a CUDA launch without a block size runs with (Warp's default; the CPU resolves any
block size to its own when loading)."""

_NATIVE_WRITERS = ("array_scan", "radix_sort_pairs", "segmented_sort_pairs", "runlength_encode", "array_sum",
                   "array_inner")
"""wp.utils functions that write arrays in native code, not through a kernel launch (mujoco_warp's
sweep-and-prune broad phase and sparse sort use them): skipped, as their inputs are not computed
in a dry run."""


@contextlib.contextmanager
def _recording(found: dict, query_sizes: bool):
    """Within the block Warp launches are recorded in ``found`` ({(id(module), block_dim):
    (module, block_dim)}) and not run; copies, fills, native array writers and graph launches do
    nothing. With ``query_sizes`` the occupancy query (``wp.get_suggested_block_size``, which
    loads its kernel's module) records that module and answers the default block size."""

    def record(kernel, dim, block_dim) -> None:
        module = getattr(kernel, "module", None)
        # an empty launch (mujoco_warp's kernels for features the model lacks run on 0 threads)
        # loads nothing: Warp skips it
        empty = dim is not None and any(int(n) == 0 for n in (dim if isinstance(dim, (list, tuple)) else [dim]))
        if module is not None and not empty:
            block_dim = block_dim if block_dim and block_dim > 0 else _DEFAULT_BLOCK_DIM
            found.setdefault((id(module), block_dim), (module, block_dim))

    def launch(kernel, dim=None, *args, block_dim=None, **kwargs):
        record(kernel, dim, block_dim)

    def launch_tiled(*args, **kwargs):
        kernel = args[0] if args else kwargs.get("kernel")
        dim = args[1] if len(args) > 1 else kwargs.get("dim")
        record(kernel, dim, kwargs.get("block_dim"))

    def suggested_block_size(kernel, device=None):
        record(kernel, None, None)
        return _DEFAULT_BLOCK_DIM, 1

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
               (wp, "capture_if", capture_if), (wp, "capture_launch", nothing), (wp, "copy", nothing)]
    patches += [(wp.array, name, nothing) for name in ("zero_", "fill_", "assign")]
    patches += [(wp.utils, name, nothing) for name in _NATIVE_WRITERS]
    if query_sizes:
        patches.append((wp, "get_suggested_block_size", suggested_block_size))
    patches = [(owner, name, new) for owner, name, new in patches if hasattr(owner, name)]
    saved = [(owner, name, getattr(owner, name)) for owner, name, _ in patches]
    with _LOCK:
        try:
            for owner, name, new in patches:
                setattr(owner, name, new)
            yield found
        finally:
            for owner, name, old in saved:
                setattr(owner, name, old)


def launched_modules(fn: Callable[[], object], query_sizes: bool = True) -> list[tuple[object, int]]:
    """(module, block_dim) of every Warp launch ``fn`` makes, found by running it dry. A launch
    whose block size comes from the occupancy query records the default size when
    ``query_sizes`` (the query's module is what must load first), its own size otherwise."""
    found: dict = {}
    with _recording(found, query_sizes):
        fn()
    return list(found.values())


def compile_modules(modules: list[tuple[object, int]], device: str, workers: int) -> int:
    """Load (compiling what the kernel cache lacks) ``modules`` on ``device`` with ``workers``
    threads; returns how many were given.

    One pool for every block size: ``wp.force_load`` takes one block size a call, and calls made
    one after another, a group per size, wait for each group's largest module. For the ALMA
    model the two convex-collision modules, the largest, run at 64 threads a block, the
    primitive narrow phase at 256 and the solver at 32. A module's block sizes load in one task,
    one after another, so that no module is compiled by two threads at once."""
    from concurrent.futures import ThreadPoolExecutor

    sizes: dict[int, tuple[object, list[int]]] = {}
    for module, block_dim in modules:
        sizes.setdefault(id(module), (module, []))[1].append(block_dim)

    def load(module, block_dims: list[int]) -> None:
        for block_dim in block_dims:
            wp.force_load(device=device, modules=[module], block_dim=block_dim, max_workers=0)

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        for task in [pool.submit(load, m, dims) for m, dims in sizes.values()]:
            task.result()
    return len(modules)


def precompile(fn: Callable[[], object], device: str, workers: int | None = None) -> int:
    """Compile the modules ``fn`` launches before it runs for real (``workers`` threads, default
    one per core; 0 or 1: nothing done, Warp compiles at each first launch). Returns the number
    of modules handed to Warp."""
    workers = default_workers() if workers is None else workers
    if workers <= 1:
        return 0
    done: set = set()
    # the start-up line's own figure: where a settle or a first rollout waited for compiling
    with timed("kernels precompiled"):
        # On CUDA a second pass with the occupancy query answered for real (its modules are
        # loaded by then) finds the block sizes the launches that ask for one will use; the CPU
        # answers (1, 1).
        for query_sizes in (True, False) if device.startswith("cuda") else (True,):
            # a function the dry run cannot walk, or a parallel load that fails, still runs: its
            # modules then compile at their first launches, where a real error shows as it would
            try:
                with wp.ScopedDevice(device):
                    modules = launched_modules(fn, query_sizes)
                new = [(m, b) for m, b in modules if (id(m), b) not in done]
                compile_modules(new, device, workers)
            except Exception as exc:  # noqa: BLE001
                warnings.warn(f"kernel modules not precompiled ({type(exc).__name__}: {exc}); Warp compiles them "
                              "at their first launch", RuntimeWarning, stacklevel=2)
                return len(done)
            done.update((id(m), b) for m, b in new)
    return len(done)
