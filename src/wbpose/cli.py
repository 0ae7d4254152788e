"""``key=value`` command lines: values parsed as YAML, keys checked, errors exit 2.

Every command of the package takes its arguments in this one form: train.py, play.py, deploy.py,
the tools (``python -m wbpose.tools.ship``, ``.logs``, ``.compare``, ``.workspace``), the benchmarks
(``python -m wbpose.bench``) and the terrain export (``python -m wbpose.terrains export``).
``-h``/``--help`` prints the command's module docstring, and its ``help_appendix()`` where it has
one. A mistyped key is named with the closest valid one; a value of the wrong type names the
expected type; an argument written ``--key value`` or ``--key=value`` is answered with its
``key=value`` form. A command declares a ``Bound`` (``wbpose.config``) beside its keys' defaults
for each number some values of which mean nothing (``{"episodes": COUNT, "max_steps":
NON_NEGATIVE}``); a given value out of it is refused as ``episodes must be >= 1, got 0``. Only given values are checked: a default may be a
sentinel for "not given" (``action_std=0.0``).

Library code raises ``wbpose.errors.ConfigError`` for bad input; ``run`` alone turns it into
``error: ...`` on stderr and exit status 2.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import Any

import yaml

from wbpose.config import Bound, check_value, show
from wbpose.errors import ConfigError, closest

__all__ = ["HELP_FLAGS", "check_argument", "parse_overrides", "resolve", "run", "usage"]


def _flag_hints(argv: Sequence[str]) -> str:
    """The ``key=value`` form of the flag-style arguments in ``argv`` (``--key value ...``,
    ``--key=value``): each key with its dashes as underscores and the values that followed it,
    a list where there were several."""
    hints = []
    for i, arg in enumerate(argv):
        if not arg.startswith("--"):
            continue
        key, sep, raw = arg.lstrip("-").partition("=")
        key = key.replace("-", "_") or "key"
        if sep:
            hints.append(f"{key}={raw}")
            continue
        values = []
        for value in argv[i + 1:]:
            if value.startswith("-") and not _is_number(value) or "=" in value:
                break
            values.append(value)
        hints.append(f"{key}=" + ("<value>" if not values else values[0] if len(values) == 1
                                  else f"[{','.join(values)}]"))
    return " ".join(hints)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _sized(key: str, value: Any) -> Any:
    """``value``, unless it holds an integer outside int64 (in a list or mapping too): no count,
    size or seed means one, and the code that reads numbers as floats could not even convert it."""
    def ints(v):
        if isinstance(v, dict):
            return [i for x in v.values() for i in ints(x)]
        if isinstance(v, list):
            return [i for x in v for i in ints(x)]
        return [v] if isinstance(v, int) and not isinstance(v, bool) else []

    big = [v for v in ints(value) if not -2 ** 63 <= v < 2 ** 63]
    if big:
        raise ConfigError(f"{key}: a number of {len(str(abs(big[0])))} digits is too large (int64: below 2^63)")
    return value


def parse_overrides(argv: Sequence[str]) -> dict[str, Any]:
    """``key=value`` arguments as {key: value}, each value parsed as YAML (``3`` an int, ``[1, 2]``
    a list, ``null`` None, an empty value ""); anything else is a ConfigError."""
    out: dict[str, Any] = {}
    if any(arg.startswith("--") for arg in argv):
        raise ConfigError(f"write {_flag_hints(argv)} (arguments are key=value)")
    given: dict[str, str] = {}
    for arg in argv:
        key, sep, raw = arg.partition("=")
        if not sep or not key:
            raise ConfigError(f"expected key=value, got {arg!r}")
        if key in given:  # which one was meant is a guess either way
            raise ConfigError(f"{key} is given twice ({given[key]} and {arg}): pass it once")
        given[key] = arg
        try:
            out[key] = _sized(key, yaml.safe_load(raw) if raw != "" else "")
        except yaml.YAMLError as exc:  # its text spans several lines, with a caret under the spot
            what = " ".join(str(p) for p in (getattr(exc, "context", None), getattr(exc, "problem", None)) if p)
            raise ConfigError(f"{key}: cannot parse value {raw!r} as YAML: {what or 'malformed'}") from None
    return out


def positional(argv: Sequence[str], spec: Sequence[tuple[str, type, Any, Bound | None]]) -> list[Any]:
    """Positional arguments by ``spec``, one ``(name, type, default, bound)`` each in order: those
    not given take their default; too many, a value of another type or one out of its bound is a
    ConfigError naming the argument (the analysis scripts' form, ``script.py 32 1.5``)."""
    if len(argv) > len(spec):
        raise ConfigError(f"at most {len(spec)} arguments ({', '.join(n for n, *_ in spec)}), got {len(argv)}")
    out = []
    for i, (name, kind, default, bound) in enumerate(spec):
        if i >= len(argv):
            out.append(default)
            continue
        try:
            value = kind(argv[i])
        except ValueError:
            raise ConfigError(f"{name}: expected {kind.__name__}, got {argv[i]!r}") from None
        check_argument(name, value, bound)
        out.append(value)
    return out


def check_argument(key: str, value: Any, bound: Bound | None) -> None:
    """ConfigError ``<key> must be <rule>, got <value>`` unless ``value`` fits ``bound``: the
    form of the commands' own keys, which name the argument as it was typed."""
    if bound is not None and not bound.allows(value):
        raise ConfigError(f"{key} must be {bound.rule()}, got {show(value)}")


def resolve(overrides: dict[str, Any], defaults: dict[str, Any],
            bounds: dict[str, Bound] | None = None) -> dict[str, Any]:
    """Defaults updated by the overrides; unknown keys, mistyped values and values out of their
    key's bound (``bounds``) raise ConfigError."""
    out = dict(defaults)
    for key, value in overrides.items():
        if key not in defaults:
            raise ConfigError(f"unknown argument {key!r}{closest(key, sorted(defaults))} "
                              f"(valid: {', '.join(sorted(defaults))})")
        out[key] = check_value(key, value, defaults[key])
        check_argument(key, out[key], (bounds or {}).get(key))
    return out


HELP_FLAGS = ("-h", "--help", "help")


def usage(main: Callable[..., Any]) -> str:
    """The help text of a command: the docstring of the module that defines its ``main``, then
    what that module's ``help_appendix()`` returns where it has one (text known only at run
    time, such as the registered tasks)."""
    module = sys.modules.get(main.__module__)
    doc = (getattr(module, "__doc__", None) or main.__doc__ or "").strip() or f"{main.__module__}: key=value arguments"
    appendix = getattr(module, "help_appendix", None)
    return f"{doc}\n\n{appendix().strip()}" if callable(appendix) else doc


def run(main: Callable[[list[str]], int | None], argv: Sequence[str] | None = None) -> int:
    """``main(argv)`` as a command: ``-h``/``--help``/``help`` print its usage (exit 0), a
    ConfigError prints ``error: ...`` (exit 2)."""
    args = list(sys.argv[1:] if argv is None else argv)
    if any(a in HELP_FLAGS for a in args):
        print(usage(main))
        return 0
    try:
        return int(main(args) or 0)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
