"""``key=value`` command lines: values parsed as YAML, keys checked, errors exit 2.

Shared by train.py, play.py, deploy.py and ship; ``-h``/``--help`` prints the command's module
docstring. A mistyped key is named with the closest valid one; a value
of the wrong type names the expected type. ``CliError`` carries the message; ``run`` turns it
into ``error: ...`` on stderr and exit status 2.
"""

from __future__ import annotations

import difflib
import sys
from collections.abc import Callable, Sequence
from typing import Any

import yaml


class CliError(Exception):
    """Bad command-line input: reported in one line, exit status 2."""


def parse_overrides(argv: Sequence[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for arg in argv:
        key, sep, raw = arg.partition("=")
        if not sep or not key:
            raise CliError(f"expected key=value, got {arg!r}")
        try:
            out[key] = yaml.safe_load(raw) if raw != "" else ""
        except yaml.YAMLError as exc:
            raise CliError(f"{key}: cannot parse value {raw!r}: {exc}") from None
    return out


def closest(name: str, valid: Sequence[str]) -> str:
    match = difflib.get_close_matches(name, list(valid), n=1, cutoff=0.5)
    return f"; did you mean {match[0]!r}?" if match else ""


def check_value(key: str, value: Any, default: Any) -> Any:
    """``value`` converted to the type of ``default`` where that is lossless, else CliError."""
    if default is None or value is None:
        return value
    kind = type(default)
    if kind is bool:
        if isinstance(value, bool):
            return value
    elif kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):  # YAML 1.1 reads 3e-4 (no dot) as a string
            try:
                return float(value)
            except ValueError:
                pass
    elif kind is str:
        if isinstance(value, (str, int, float)) and not isinstance(value, bool):
            return str(value)
    elif isinstance(value, kind):
        return value
    raise CliError(f"{key}: expected {kind.__name__}, got {type(value).__name__} {value!r}")


def resolve(overrides: dict[str, Any], defaults: dict[str, Any]) -> dict[str, Any]:
    """Defaults updated by the overrides; unknown keys and mistyped values raise CliError."""
    out = dict(defaults)
    for key, value in overrides.items():
        if key not in defaults:
            raise CliError(f"unknown argument {key!r}{closest(key, sorted(defaults))} "
                           f"(valid: {', '.join(sorted(defaults))})")
        out[key] = check_value(key, value, defaults[key])
    return out


HELP_FLAGS = ("-h", "--help", "help")


def usage(main: Callable[..., Any]) -> str:
    """The help text of a command: the docstring of the module that defines its ``main``."""
    doc = getattr(sys.modules.get(main.__module__), "__doc__", None) or main.__doc__ or ""
    return doc.strip() or f"{main.__module__}: key=value arguments"


def run(main: Callable[[list[str]], int | None], argv: Sequence[str] | None = None) -> int:
    """``main(argv)`` as a command: ``-h``/``--help``/``help`` print its usage (exit 0), a CliError
    prints ``error: ...`` (exit 2)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in HELP_FLAGS for a in args):
        print(usage(main))
        return 0
    try:
        return int(main(args) or 0)
    except CliError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
