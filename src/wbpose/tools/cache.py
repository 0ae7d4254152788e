"""The caches a run fills, and their copy for another host: ``python -m wbpose.tools.cache``.

    (no argument)              where the two caches are and what they hold
    pack=<file.tar.gz>         both caches in one archive (.tar.gz, .tar.xz or .tar; written atomically)
    unpack=<file.tar.gz>       an archive's caches into this host's; files already there are kept,
                               and a truncated or corrupt archive adds nothing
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

import contextlib
import io
import json
import os
import shutil
import sys
import tarfile
import tempfile
import zlib
from pathlib import Path

from wbpose.cli import parse_overrides, resolve
from wbpose.errors import ConfigError
from wbpose.io import atomic_path, check_output_path

try:
    from lzma import LZMAError
except ImportError:  # a Python built without lzma, which reads no .tar.xz either
    LZMAError = OSError

EXTRA = {"pack": "", "unpack": "", "clear": ""}
CLEAR = ("warp", "states", "all")
MODES = {".tar.gz": "gz", ".tgz": "gz", ".tar.xz": "xz", ".tar": ""}
# what a damaged archive raises while it is read: a truncated stream (EOFError, tarfile's
# "unexpected end of data"), bad compressed data (zlib, lzma, gzip's BadGzipFile, an OSError)
UNREADABLE = (tarfile.TarError, EOFError, OSError, zlib.error, LZMAError)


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
    except UNREADABLE as exc:
        raise ConfigError(f"unpack={path}: not a readable archive ({exc})") from None
    added = kept = 0
    with tar:
        members = _members(tar, path)
        if "manifest.json" not in members or not members["manifest.json"].isfile():
            raise ConfigError(f"unpack={path}: not an archive of this tool (no manifest.json)")
        try:
            manifest = json.loads(_read(tar, members["manifest.json"], path))
            packed_warp = manifest["warp_folder"]
        except (KeyError, ValueError, TypeError):
            raise ConfigError(f"unpack={path}: not an archive of this tool (no manifest.json)") from None
        _check_folder_name(packed_warp, path)
        targets = {f"warp/{packed_warp}/": warp.parent / packed_warp, "wbpose/": states}
        plan = []
        for member in members.values():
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
            if (root / rel).exists():
                kept += 1
            else:
                plan.append((member, root, root / rel))
        # every file is read out whole before the first one is put in place: an archive that
        # turns out truncated or corrupt half-way leaves the caches as they were
        with contextlib.ExitStack() as stack:
            staging: dict[Path, Path] = {}
            staged = []
            for member, root, dest in plan:
                if root not in staging:
                    staging[root] = stack.enter_context(_staging_folder(root))
                tmp = staging[root] / str(len(staged))
                _copy_out(tar, member, tmp, path)
                staged.append((tmp, dest))
            for tmp, dest in staged:
                if dest.exists():  # put there since it was looked for: the file already there wins
                    kept += 1
                    continue
                try:
                    dest.parent.mkdir(parents=True, exist_ok=True)
                    os.replace(tmp, dest)
                except OSError as exc:
                    raise ConfigError(f"unpack={path}: cannot write {dest} ({exc.strerror or exc}); "
                                      f"{added} files were unpacked before it") from None
                added += 1
    note = ""
    if packed_warp != warp.name:
        note = (f"\nnote: the archive's kernels are Warp {packed_warp}'s, this Warp is {warp.name}: it compiles "
                f"its own (the states apply)")
    return f"unpacked {added} files from {path}, kept {kept} already here{note}"


def _damaged(path: Path, exc: BaseException) -> ConfigError:
    return ConfigError(f"unpack={path}: the archive is truncated or corrupt ({exc or type(exc).__name__}); "
                       f"nothing was unpacked")


def _members(tar: tarfile.TarFile, path: Path) -> dict[str, tarfile.TarInfo]:
    """The archive's members by name, every header read (through the whole file)."""
    try:
        members = {m.name: m for m in tar.getmembers()}
        tar.fileobj.seek(tar.offset)
        end = tar.fileobj.read(2 * tarfile.BLOCKSIZE)
    except UNREADABLE as exc:
        raise _damaged(path, exc) from None
    # tarfile ends the list at the first header it cannot read; where a whole archive has the two
    # zero blocks that end every tar, a cut or damaged one has the rest of a header, or nothing
    if end != bytes(2 * tarfile.BLOCKSIZE):
        raise _damaged(path, EOFError("no end-of-archive blocks after the last whole member"))
    return members


def _read(tar: tarfile.TarFile, member: tarfile.TarInfo, path: Path) -> bytes:
    try:
        return tar.extractfile(member).read()
    except UNREADABLE as exc:
        raise _damaged(path, exc) from None


def _copy_out(tar: tarfile.TarFile, member: tarfile.TarInfo, dest: Path, path: Path) -> None:
    """``member``'s bytes into the new file ``dest``: a read that fails is the archive's fault, a
    write that fails this host's."""
    source = tar.extractfile(member)
    try:
        out = open(dest, "xb")
    except OSError as exc:
        raise ConfigError(f"cannot write {dest}: {exc.strerror or exc}") from None
    with out:
        while True:
            try:
                chunk = source.read(1 << 20)
            except UNREADABLE as exc:
                raise _damaged(path, exc) from None
            if not chunk:
                return
            try:
                out.write(chunk)
            except OSError as exc:
                raise ConfigError(f"cannot write {dest}: {exc.strerror or exc}") from None


@contextlib.contextmanager
def _staging_folder(root: Path):
    """A temporary folder on ``root``'s file system (in its nearest existing folder, so that
    nothing is created at ``root`` before a file lands there), removed with what is left in it."""
    near = next(p for p in (root, *root.parents) if p.exists())
    try:
        folder = Path(tempfile.mkdtemp(dir=near, prefix=".wbpose-unpack."))
    except OSError as exc:
        raise ConfigError(f"cannot write in {near}: {exc.strerror or exc}") from None
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _check_folder_name(name: object, path: Path) -> None:
    """The manifest's ``warp_folder``: pack writes the name of Warp's version folder (``1.10.0``),
    one plain name; anything else would put the kernels outside the Warp cache."""
    if not isinstance(name, str) or name in ("", ".", "..") or any(c in name for c in "/\\\0"):
        raise ConfigError(f"unpack={path}: the manifest's warp_folder {name!r} is not a folder name "
                          f"(pack writes Warp's version, such as 1.10.0)")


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
