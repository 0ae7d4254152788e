"""The caches a run fills, and their copy for another host: ``python -m wbpose.tools.cache``.

    (no argument)              where the two caches are and what they hold
    pack=<file.tar.gz>         both caches in one archive (.tar.gz, .tar.xz or .tar; written atomically)
    unpack=<file.tar.gz>       an archive's caches into this host's; files already there are kept
    clear=warp|states|all      empty one cache or both

Two caches make a second start fast (docs/benchmarks.md, "Start-up"):
- Warp's kernel cache: the compiled kernel modules of mujoco_warp and wbpose, one folder per
  module under one folder per Warp version: ``$WARP_CACHE_PATH`` or ``~/.cache/warp``. A module
  compiles again when its source or the model it was made for changes.
- wbpose's: the settled reset states of each robot, terrain and settings
  (``initial_states/*.npz``) and the walked states of the locomotion collector:
  ``$WBPOSE_CACHE`` or ``~/.cache/wbpose``.

An archive packed on one host and unpacked on another with the same Warp, mujoco_warp and GPU
architecture skips the compiling there: for a host that starts fresh each time (a cluster's
job, a container), pack after the first run and unpack before the next. The archive's
``manifest.json`` names the versions it was packed under; unpacking under another Warp version
puts its kernels where that version's Warp does not look, and says so.
"""

from __future__ import annotations

import io
import json
import shutil
import sys
import tarfile
from pathlib import Path

from wbpose.cli import parse_overrides, resolve
from wbpose.errors import ConfigError
from wbpose.io import atomic_path, check_output_path

EXTRA = {"pack": "", "unpack": "", "clear": ""}
CLEAR = ("warp", "states", "all")
MODES = {".tar.gz": "gz", ".tgz": "gz", ".tar.xz": "xz", ".tar": ""}


def warp_cache() -> Path:
    """This Warp version's kernel cache (Warp initialised)."""
    from wbpose.startup import kernel_cache_dir

    folder = kernel_cache_dir()
    if folder is None:
        raise ConfigError("Warp has no kernel cache folder here (wp.config.kernel_cache_dir is unset)")
    return folder


def states_cache() -> Path:
    from wbpose.envs.initial_states import cache_dir

    return cache_dir()


def versions() -> dict[str, str]:
    import warp as wp

    out = {"warp": str(wp.config.version)}
    try:
        from importlib.metadata import version

        out["mujoco_warp"] = version("mujoco-warp")
        out["mujoco"] = version("mujoco")
    except Exception:  # an install without its metadata: the versions are advisory only
        pass
    return out


def _size(folder: Path) -> tuple[int, int]:
    files = [p for p in folder.rglob("*") if p.is_file()] if folder.is_dir() else []
    return len(files), sum(p.stat().st_size for p in files)


def describe() -> str:
    warp, states = warp_cache(), states_cache()
    modules = [p for p in warp.iterdir() if p.is_dir()] if warp.is_dir() else []
    wn, wb = _size(warp)
    lines = [f"Warp kernel cache   {warp}  ({len(modules)} modules, {wb / 1e6:.1f} MB; "
             f"$WARP_CACHE_PATH moves it; Warp {versions()['warp']})"]
    sn, sb = _size(states)
    lines.append(f"wbpose cache        {states}  ({sn} files, {sb / 1e6:.1f} MB; $WBPOSE_CACHE moves it)")
    for path in sorted((states / "initial_states").glob("*.npz")) if states.is_dir() else []:
        lines.append(f"  {path.name}  {path.stat().st_size / 1e6:.1f} MB")
    return "\n".join(lines)


def _mode(path: Path, key: str) -> str:
    for suffix, mode in MODES.items():
        if path.name.endswith(suffix):
            return mode
    raise ConfigError(f"{key}={path}: an archive ends in {', '.join(MODES)}")


def pack(path: Path) -> str:
    mode = _mode(path, "pack")
    check_output_path(path, "pack")
    warp, states = warp_cache(), states_cache()
    manifest = {"versions": versions(), "warp_folder": warp.name}
    count = 0
    with atomic_path(path) as tmp, tarfile.open(tmp, f"w:{mode}" if mode else "w") as tar:
        data = json.dumps(manifest, indent=1).encode()
        info = tarfile.TarInfo("manifest.json")
        info.size = len(data)
        tar.addfile(info, io.BytesIO(data))
        for root, arc in ((warp, f"warp/{warp.name}"), (states, "wbpose")):
            if root.is_dir():
                for file in sorted(p for p in root.rglob("*") if p.is_file() and not p.name.startswith(".")):
                    tar.add(file, arcname=f"{arc}/{file.relative_to(root).as_posix()}", recursive=False)
                    count += 1
    return f"packed {count} files into {path} ({path.stat().st_size / 1e6:.1f} MB; {manifest['versions']})"


def unpack(path: Path) -> str:
    if not path.is_file():
        raise ConfigError(f"unpack={path}: no such file")
    mode = _mode(path, "unpack")
    warp, states = warp_cache(), states_cache()
    try:
        tar = tarfile.open(path, f"r:{mode}" if mode else "r")
    except (tarfile.TarError, OSError) as exc:
        raise ConfigError(f"unpack={path}: not a readable archive ({exc})") from None
    added = kept = 0
    with tar:
        try:
            manifest = json.load(tar.extractfile("manifest.json"))
            packed_warp = str(manifest["warp_folder"])
        except (KeyError, ValueError, TypeError, AttributeError):
            raise ConfigError(f"unpack={path}: not an archive of this tool (no manifest.json)") from None
        targets = {f"warp/{packed_warp}/": warp.parent / packed_warp, "wbpose/": states}
        for member in tar.getmembers():
            if not member.isfile():
                continue
            for prefix, root in targets.items():
                if member.name.startswith(prefix):
                    rel = Path(member.name[len(prefix):])
                    break
            else:
                continue
            if rel.is_absolute() or ".." in rel.parts:
                raise ConfigError(f"unpack={path}: unsafe path {member.name!r} in the archive")
            dest = root / rel
            if dest.exists():
                kept += 1
                continue
            dest.parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(dest) as tmp, open(tmp, "wb") as out:
                shutil.copyfileobj(tar.extractfile(member), out)
            added += 1
    note = ""
    if packed_warp != warp.name:
        note = (f"\nnote: the archive's kernels are Warp {packed_warp}'s, this Warp is {warp.name}: it compiles "
                f"its own (the states apply)")
    return f"unpacked {added} files from {path}, kept {kept} already here{note}"


def clear(which: str) -> str:
    roots = {"warp": [warp_cache()], "states": [states_cache()]}
    roots["all"] = roots["warp"] + roots["states"]
    done = []
    for root in roots[which]:
        if root.is_dir():
            shutil.rmtree(root)
            done.append(str(root))
    return "removed " + (", ".join(done) if done else "nothing (the caches were empty)")


def main(argv: list[str]) -> int:
    args = resolve(parse_overrides(argv), EXTRA)
    import warp as wp

    wp.config.quiet = True  # no banner before the answer (as wbpose.sim.warp_logging(False))
    wp.config.log_level = getattr(wp, "LOG_WARNING", wp.config.log_level)
    given = [k for k in EXTRA if args[k]]
    if len(given) > 1:
        raise ConfigError(f"{' and '.join(given)}: pass one of pack=, unpack=, clear=")
    if args["clear"] and args["clear"] not in CLEAR:
        raise ConfigError(f"clear={args['clear']}: one of {', '.join(CLEAR)}")
    if args["pack"]:
        print(pack(Path(args["pack"])))
    elif args["unpack"]:
        print(unpack(Path(args["unpack"])))
    elif args["clear"]:
        print(clear(str(args["clear"])))
    else:
        print(describe())
    return 0


if __name__ == "__main__":
    from wbpose.cli import run

    sys.exit(run(main))
