"""Compile on this (CPU) machine the CUDA kernels a GPU training run loads, into a warp cache
tarball the device kit restores (``.devkit/warp-cache.tar.xz``, carried in the first call).

    pip install --no-deps --target /tmp/kit warp-lang==1.19.0 mujoco==4.0.1 mujoco-core==4.0.1 mujoco-warp==4.0.0
    PYTHONPATH=/tmp/kit python scripts/warp_aot.py [out.tar.xz] [key=value ... for train.py]

A fresh GPU machine otherwise spends 80-100 s compiling before its first step. Warp's NVRTC
compiles for a GPU architecture without a GPU or driver (``wp.compile_aot_module``); the GPU
machines are sm_90 (H100, H200) with a driver older than Warp's toolkit, where Warp loads
``.sm90.cubin`` files. The kernel cache is per Warp version and per kernel source, so run this
under the kit's warp-lang and mujoco-warp (``../shared/device/pack.sh``'s pins), not the ones
installed here: mujoco_warp 4.2.0's kernels hash differently from the kit's 4.0.0.

The module set is what a short CPU training run loads (the task's model, its terrain, the
reset path). A CPU launch loads each module's block_dim=1 variant; this compiles each module's
default variant, which is what untiled CUDA launches use. Tiled launches (explicit block_dim)
and kernels that mujoco_warp builds only on CUDA are not covered and still compile on the GPU.
Which loads hit is in the GPU log: Warp prints "(cached)" or "(compiled)" per module.
"""

from __future__ import annotations

import os
import sys
import tarfile
import tempfile
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    out = Path(argv[0] if argv and argv[0].endswith(".tar.xz") else ".devkit/warp-cache.tar.xz").resolve()
    overrides = [a for a in argv if not a.endswith(".tar.xz")]
    with tempfile.TemporaryDirectory(prefix="warp-aot-") as scratch:
        cache = Path(scratch)
        os.environ["WARP_CACHE_PATH"] = str(cache / "cpu")  # the CPU run's own kernels stay out of the tarball
        import warp as wp

        from wbpose.apps import train
        from wbpose.cli import run
        from wbpose.config import atomic_path

        rc = run(train.main, ["task=pose_tracking", "device=cpu", "num_envs=16", "max_iterations=1",
                              f"log_root={cache / 'logs'}", *overrides])
        if rc:
            return rc
        from warp._src import context

        loaded = [m for m in context.user_modules.values() if m.execs]
        gpu_dir = cache / "gpu" / wp.config.version
        gpu_dir.mkdir(parents=True)
        start, done, failed = time.time(), 0, []
        for module in loaded:
            try:
                wp.compile_aot_module(module, arch=90, module_dir=gpu_dir / module.get_module_identifier())
                done += 1
            except RuntimeError as exc:  # a module AOT cannot take (no kernel but generic ones): skip it
                failed.append(f"{module.name}: {type(exc).__name__}")
        print(f"compiled {done} of {len(loaded)} modules for sm_90 in {time.time() - start:.0f} s")
        for line in failed:
            print("  skipped", line)
        with atomic_path(out) as tmp, tarfile.open(tmp, "w:xz") as tar:
            tar.add(gpu_dir, arcname=wp.config.version)
    print(f"{out}: {out.stat().st_size / 1e6:.1f} MB (warp {wp.config.version})")
    return 0

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
