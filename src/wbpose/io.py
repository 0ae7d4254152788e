"""Files: atomic writes, output paths checked before the work, YAML, content hashes, the code
state a run records.

Every file wbpose writes (checkpoints, params/, reports, exports, meshes) goes through
``atomic_path``: written beside its target and renamed onto it, so an interrupted run never
leaves half a file where a whole one was. Output paths are checked up front (``check_output_path``,
``check_output_dir`` for folders), writability included, so that a long rollout does not end on
an unwritable report. Unusable paths and malformed files raise ``ConfigError``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import yaml

from wbpose.errors import ConfigError


def load_yaml(path: str | Path) -> Any:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        return yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"malformed YAML in {path}: {exc}") from None


def load_json(path: str | Path, what: str = "JSON file") -> Any:
    """A JSON file's content; a file that is missing, unreadable or no JSON is a ConfigError naming
    it as ``what`` (e.g. "play.py report")."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc}") from None


def dump_yaml(data: Any, path: str | Path) -> None:
    """Plain data (``wbpose.config.to_dict`` gives a config's) as YAML in its own key order, atomically."""
    atomic_write_text(path, yaml.safe_dump(data, sort_keys=False))


def file_sha256(path: str | Path) -> str:
    """The hex SHA-256 of a file's bytes."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write through a temporary file in the same folder and rename: never a half file."""
    _atomic_write(path, text, "w")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """atomic_write_text for bytes."""
    _atomic_write(path, data, "wb")


def _atomic_write(path: str | Path, data: str | bytes, mode: str) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, mode) as f:
            f.write(data)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """A temporary path beside ``path`` (same suffix, so writers that go by it still do) to
    write to; renamed onto ``path`` when the block ends without error, removed otherwise. The
    file gets the mode a plain ``open`` would give it. An unwritable ``path`` is a ConfigError."""
    path = Path(path)
    check_output_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    except OSError as exc:
        raise ConfigError(f"cannot write {path}: {exc.strerror or exc}") from None
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def remove_stale_temporaries(folder: str | Path) -> list[Path]:
    """Remove the temporary files that ``atomic_path`` left in ``folder`` when its process was
    killed mid-write (``.<name>.<8 random characters><suffix>``: never a finished file, which
    is renamed onto its own name); returns them. For a folder one process writes, such as a
    run's, at the start of that process."""
    folder = Path(folder)
    stale = [p for p in folder.glob(".*") if p.is_file() and _TEMPORARY.fullmatch(p.name)] if folder.is_dir() else []
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


_TEMPORARY = re.compile(r"\..+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)?")


def check_output_path(path: str | Path, key: str = "", suffixes: tuple[str, ...] = ()) -> Path:
    """``path`` as a file to be written, checked before any work is done: not a folder, no
    file where a parent folder must be, (when given) one of ``suffixes``, and a nearest existing
    folder that this process can write in (``check_writable``); else ConfigError. ``key`` names
    the argument in the message (``report=<path>: ...``)."""
    path = Path(path)
    name = f"{key}={path}" if key else str(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise ConfigError(f"{name}: the file must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise ConfigError(f"{name} is a folder; name a file to write")
    check_writable(_nearest_existing(path.parent, name), name)
    return path


def check_output_dir(path: str | Path, key: str = "") -> Path:
    """``path`` as a folder that files will be written under (created if missing), checked like
    ``check_output_path``: not a file, no file where a parent folder must be, and writable where
    it exists or where it would be created."""
    path = Path(path)
    name = f"{key}={path}" if key else str(path)
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{name} is a file; name a folder")
    check_writable(_nearest_existing(path, name), name)
    return path


def _nearest_existing(path: Path, name: str) -> Path:
    """``path`` or its nearest ancestor that exists, which must be a folder."""
    for folder in (path, *path.parents):
        if folder.exists():
            if not folder.is_dir():
                raise ConfigError(f"{name}: {folder} is a file, not a folder")
            return folder
    return Path(".")


def check_writable(folder: Path, name: str) -> None:
    """ConfigError naming ``name`` unless a file can be created in ``folder``. Permission bits
    alone do not tell (root writes through a read-only mode; /proc grants write access but
    takes no new files), so a probe file is created and removed as well."""
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"{name}: cannot write in {folder} (permission denied)")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".wbpose-probe.")
    except OSError as exc:
        raise ConfigError(f"{name}: cannot create a file in {folder} ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def code_state(source: str | Path | None = None) -> tuple[dict, str | None]:
    """Which code ``source`` (default: the wbpose package) is: (record, diff). The record holds
    the git checkout, commit, branch and ``git status --porcelain`` lines; the diff is ``git
    diff HEAD`` there (staged and unstaged changes of tracked files; untracked files are named
    by the status). Outside a git checkout, without git, or where git fails, the record says so
    (``commit: null`` and the reason) and the diff is None: recording never stops a run."""
    source = Path(source if source is not None else Path(__file__).resolve().parent)
    folder = source if source.is_dir() else source.parent
    record: dict[str, Any] = {"source": str(source)}

    def git(*args: str) -> str:
        out = subprocess.run(["git", "-C", str(folder), *args], capture_output=True, text=True,
                             errors="replace", timeout=60)
        if out.returncode != 0:
            raise RuntimeError((out.stderr.strip().splitlines() or [f"git {args[0]} failed"])[-1])
        return out.stdout

    try:
        root = git("rev-parse", "--show-toplevel").strip()
        # a package installed into site-packages inside some other checkout is no file of it
        if not git("ls-files", "--", str(source)).strip():
            raise RuntimeError(f"{source} is not tracked by the git checkout {root}")
        commit = git("rev-parse", "HEAD").strip()
        branch = git("rev-parse", "--abbrev-ref", "HEAD").strip()
        status = git("status", "--porcelain").splitlines()
        diff = git("diff", "HEAD")
    except FileNotFoundError:
        return {**record, "commit": None, "reason": "git is not installed"}, None
    except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
        return {**record, "commit": None, "reason": f"not a git checkout: {exc}"}, None
    return {**record, "repository": root, "commit": commit, "branch": branch, "dirty": bool(status),
            "status": status}, diff


def dump_code_state(folder: str | Path, name: str, source: str | Path | None = None) -> tuple[dict, str | None]:
    """``code_state(source)`` as ``<folder>/<name>.yaml`` and, from a git checkout, its diff as
    ``<folder>/<name>.diff`` (``git apply`` takes it onto the commit), atomically; returns both."""
    folder = Path(folder)
    record, diff = code_state(source)
    if diff is not None:
        record["diff"] = f"{name}.diff"
        atomic_write_text(folder / f"{name}.diff", diff)
    dump_yaml(record, folder / f"{name}.yaml")
    return record, diff
