"""Configs are plain dataclasses; this module reads and writes them.

- ``apply_overrides(roots, {"env.episode_length_s": 8, ...})`` walks dotted paths through
  dataclass fields and dict items, rejects unknown keys (naming the closest valid one) and
  values of the wrong type (``ConfigError``, exit 2 on the command line);
- ``to_dict`` turns a config into YAML-ready data (functions and classes as "module:name");
- ``flatten`` turns such data back into dotted overrides, so ``config=<params/env.yaml>``
  applies a saved file onto the task's defaults: the round trip of a run's resolved config;
- ``check_bounds(cfg, prefix)`` refuses values a field's declared ``Bound`` rules out (a count
  of 0, a negative time step, NaN): the bounds sit next to the fields, as dataclass field
  metadata (``positive(0.005)``, ``at_least(1, 50)``, ...) and, for a term's params, as
  ``Annotated[float, POSITIVE]`` on the term function's keywords.

Reading and writing the files themselves is ``wbpose.io``'s job.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

from wbpose.errors import ConfigError, closest


@dataclasses.dataclass(frozen=True)
class Bound:
    """The values a number (or each number of a tuple) may take: finite (no NaN, no inf) unless
    ``finite`` is off, within ``low``/``high`` (excluded where ``low_open``/``high_open``), the
    elements of a tuple in non-decreasing order where ``ordered``; ``allow`` are sentinels also
    accepted (-1: "not given"). None passes: a field that may be None means something by it."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    finite: bool = True
    ordered: bool = False
    allow: tuple = ()

    def rule(self) -> str:
        lo, hi = self.low, self.high
        if lo is not None and hi is not None:
            text = f"in {'(' if self.low_open else '['}{_num(lo)}, {_num(hi)}{')' if self.high_open else ']'}"
        elif lo is not None:
            text = f"{'>' if self.low_open else '>='} {_num(lo)}"
        elif hi is not None:
            text = f"{'<' if self.high_open else '<='} {_num(hi)}"
        else:
            text = "finite" if self.finite else "a number"
        if self.ordered:
            text = f"[lo, hi] with lo <= hi, each {text}"
        if self.allow:
            text += f" (or {', '.join(_num(a) for a in self.allow)})"
        return text

    def allows(self, value: Any) -> bool:
        if value is None or value in self.allow and not isinstance(value, bool):
            return True
        if isinstance(value, (list, tuple)):
            items = list(value)
            return all(self._number_ok(v) for v in items) and \
                not (self.ordered and any(a > b for a, b in zip(items, items[1:])))
        return self._number_ok(value)

    def _number_ok(self, x: Any) -> bool:
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            return True  # a value of another kind is the type check's to refuse
        # an int is compared as it is: math.isnan would convert it to a float, which overflows past 1e308
        if isinstance(x, float) and (math.isnan(x) or (self.finite and math.isinf(x))):
            return False
        if self.low is not None and (x <= self.low if self.low_open else x < self.low):
            return False
        return not (self.high is not None and (x >= self.high if self.high_open else x > self.high))

    def check(self, key: str, value: Any) -> None:
        """ConfigError ``<key>=<value>: must be <rule>`` unless the value fits."""
        if not self.allows(value):
            raise ConfigError(f"{key}={show(value)}: must be {self.rule()}")


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def show(value: Any) -> str:
    """A value as a message quotes it: as written on a command line ([3.0, 2.0], nan, 0)."""
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(show(v) for v in value) + "]"
    return str(value)


FINITE = Bound()
POSITIVE = Bound(low=0, low_open=True)
NON_NEGATIVE = Bound(low=0)
COUNT = Bound(low=1)
"""Integers >= 1: worlds, iterations, steps, substeps, sizes."""
UNIT = Bound(low=0, high=1)
"""Probabilities and shares."""
ORDERED = Bound(ordered=True)
"""A finite [lo, hi] range."""


def bounded(default: Any, bound: Bound | Callable[[Any], Bound | None]) -> Any:
    """A dataclass field with ``default`` and its rule in the metadata: a ``Bound``, or a function
    of the config it belongs to returning one (or None: no rule), for a rule that depends on a
    sibling field (an event's interval range matters in its interval mode only)."""
    return dataclasses.field(default=default, metadata={"bounds": bound})


def positive(default: float) -> Any:
    return bounded(default, POSITIVE)


def at_least(low: float, default: Any) -> Any:
    return bounded(default, COUNT if low == 1 else Bound(low=low))


def in_range(low: float, high: float, default: Any) -> Any:
    return bounded(default, Bound(low=low, high=high))


def finite(default: Any) -> Any:
    return bounded(default, FINITE)


def field_bound(cfg: Any, name: str) -> Bound | None:
    """The rule of dataclass ``cfg``'s field ``name`` (an instance's, resolved against it).
    Looked up through the classes it derives from, so that a subclass that gives the field
    another default (``max_iterations: int = 12600``) keeps the base class's rule."""
    cls = cfg if isinstance(cfg, type) else type(cfg)
    for klass in cls.__mro__:
        f = getattr(klass, "__dataclass_fields__", {}).get(name)
        if f is not None and "bounds" in f.metadata:
            bound = f.metadata["bounds"]
            if isinstance(bound, Bound) or bound is None:
                return bound
            return bound(cfg) if not isinstance(cfg, type) else None
    return None


def path_bound(cls: type, dotted: str) -> Bound | None:
    """The rule of the field at ``dotted`` (``scene.num_envs``) below dataclass class ``cls``,
    following the fields' annotations; None where there is none."""
    *parents, last = dotted.split(".")
    for part in parents:
        try:
            hint = typing.get_type_hints(cls).get(part)
        except (NameError, TypeError):
            return None
        if not (isinstance(hint, type) and dataclasses.is_dataclass(hint)):
            return None
        cls = hint
    return field_bound(cls, last)


@dataclasses.dataclass(frozen=True)
class RobotJoints:
    """Marks a term keyword that names some of the robot's joints,
    ``joints: Annotated[tuple[str, ...], JOINTS] = ()``: the commands check the names against the
    task's robot before anything is built (``wbpose.apps.common.check_joint_names``)."""


JOINTS = RobotJoints()


@dataclasses.dataclass(frozen=True)
class CommandName:
    """Marks a term keyword that names one of the env's command terms,
    ``command: Annotated[str, COMMAND] = "ee_pose"``: the commands check the name against the
    config's commands before anything is built (``wbpose.apps.common.check_command_names``)."""


COMMAND = CommandName()


def joint_name_params(func: Any) -> list[str]:
    """The keywords of a term function (or class) marked with ``JOINTS``."""
    return [name for name, marks in _param_marks(func).items() if JOINTS in marks]


def param_default(func: Any, key: str) -> Any:
    """The default of keyword ``key`` of a term function or class (None where it has none)."""
    try:
        default = inspect.signature(func).parameters[key].default
    except (KeyError, TypeError, ValueError):
        return None
    return None if default is inspect.Parameter.empty else default


def command_name_params(func: Any) -> list[str]:
    """The keywords of a term function (or class) marked with ``COMMAND``."""
    return [name for name, marks in _param_marks(func).items() if COMMAND in marks]


def terms_of(cfg: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Every term config in a resolved config (dataclasses, dicts and lists of them), with its
    dotted key."""
    if isinstance(cfg, dict):
        return [t for k, v in cfg.items() for t in terms_of(v, f"{prefix}.{k}" if prefix else str(k))]
    if isinstance(cfg, (list, tuple)):
        return [t for i, v in enumerate(cfg) for t in terms_of(v, f"{prefix}[{i}]")]
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        return []
    found = [(prefix, cfg)] if _is_term(cfg) else []
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if isinstance(value, (dict, list, tuple)) or dataclasses.is_dataclass(value):
            found += terms_of(value, f"{prefix}.{f.name}" if prefix else f.name)
    return found


def _param_marks(func: Any) -> dict[str, tuple]:
    """The ``Annotated`` metadata on each keyword of a term function (or class's ``__init__``),
    in an ``X | None`` too: where its bounds and marks (``JOINTS``) are declared."""
    try:
        hints = typing.get_type_hints(func.__init__ if isinstance(func, type) else func, include_extras=True)
    except (NameError, TypeError, AttributeError):
        return {}
    out: dict[str, tuple] = {}
    for name, hint in hints.items():
        options = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)
        out[name] = tuple(m for o in options if typing.get_origin(o) is typing.Annotated for m in o.__metadata__)
    return out


def param_bounds(func: Any) -> dict[str, Bound]:
    """The rules a term function (or class) declares on its keywords:
    ``std: Annotated[float, POSITIVE] = 0.05`` (in an ``X | None``, too)."""
    return {name: m for name, marks in _param_marks(func).items() for m in marks if isinstance(m, Bound)}


def check_bounds(cfg: Any, prefix: str = "") -> None:
    """Walk a resolved config (dataclasses, dicts and lists of them, term configs) and raise
    ConfigError for the first value its field's ``Bound`` rules out, named by its dotted key:
    ``agent.save_interval=0: must be >= 1``. Term params are checked against the bounds their
    function declares; None (a switched-off term) is skipped."""
    if isinstance(cfg, dict):
        for key, value in cfg.items():
            check_bounds(value, f"{prefix}.{key}" if prefix else str(key))
        return
    if isinstance(cfg, (list, tuple)):
        for i, value in enumerate(cfg):
            if dataclasses.is_dataclass(value) or isinstance(value, dict):
                check_bounds(value, f"{prefix}[{i}]")
        return
    if not dataclasses.is_dataclass(cfg) or isinstance(cfg, type):
        return
    for f in dataclasses.fields(cfg):
        key = f"{prefix}.{f.name}" if prefix else f.name
        value = getattr(cfg, f.name)
        bound = field_bound(cfg, f.name)
        if bound is not None:
            bound.check(key, value)
        if _is_term(cfg) and f.name == "params" and callable(cfg.func):
            for name, rule in param_bounds(cfg.func).items():
                if name in value:
                    rule.check(f"{key}.{name}", value[name])
        elif isinstance(value, (dict, list, tuple)) or dataclasses.is_dataclass(value):
            check_bounds(value, key)


def check_value(key: str, value: Any, default: Any) -> Any:
    """``value`` converted to the type of ``default`` where that is lossless, else ConfigError."""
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
    raise ConfigError(f"{key}: expected {kind.__name__}, got {type(value).__name__} {value!r}")


def callable_name(obj: Any) -> str:
    return f"{obj.__module__}:{obj.__qualname__}"


def resolve_callable(name: str) -> Any:
    module, sep, attr = name.partition(":")
    if not sep:
        raise ConfigError(f"expected 'module:name' for a function or class, got {name!r}")
    try:
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"cannot import {name!r}: {exc}") from None
    return obj


def to_dict(cfg: Any) -> Any:
    if dataclasses.is_dataclass(cfg) and not isinstance(cfg, type):
        return {f.name: to_dict(getattr(cfg, f.name)) for f in dataclasses.fields(cfg)}
    if isinstance(cfg, dict):
        return {str(k): to_dict(v) for k, v in cfg.items()}
    if isinstance(cfg, (list, tuple)):
        return [to_dict(v) for v in cfg]
    if isinstance(cfg, Path):
        return str(cfg)
    if callable(cfg):
        return callable_name(cfg)
    return cfg


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts to dotted keys; lists and scalars are leaves."""
    if not isinstance(data, dict) or not data:
        return {prefix: data}
    out: dict[str, Any] = {}
    for key, value in data.items():
        out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _children(node: Any) -> list[str]:
    if dataclasses.is_dataclass(node):
        return [f.name for f in dataclasses.fields(node)]
    if isinstance(node, dict):
        return [str(k) for k in node]
    return []


def _coerce(path: str, value: Any, current: Any) -> Any:
    if callable(current) and not isinstance(current, type) or isinstance(current, type):
        if callable(value):
            return value
        if isinstance(value, str):
            return resolve_callable(value)
        raise ConfigError(f"{path}: expected 'module:name', got {value!r}")
    if isinstance(current, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__} {value!r}")
        if current and len(value) == len(current):
            return tuple(check_value(f"{path}[{i}]", v, c) for i, (v, c) in enumerate(zip(value, current)))
        return tuple(value)
    if isinstance(current, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__} {value!r}")
        return list(value)
    if isinstance(current, dict):
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: expected a mapping, got {type(value).__name__} {value!r}")
        return value
    if isinstance(current, Path):
        return Path(str(value))
    return check_value(path, value, current)


_SCALARS = {bool: False, int: 0, float: 0.0, str: ""}
_UNCHECKED = object()  # _by_hint's answer where an annotation says too little


def _by_hint(path: str, value: Any, hint: Any) -> Any:
    """``value`` checked and converted against a type annotation (``float``, ``tuple[float,
    float]``, ``tuple[int, ...]``, ``list[str]``, ``X | None``, a config dataclass); ``_UNCHECKED``
    where the annotation says too little (``Any``, a callable, a dict)."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            return _by_hint(path, value, options[0])
        return _UNCHECKED
    if hint in _SCALARS:
        if value is None:
            raise ConfigError(f"{path}: expected {hint.__name__}, got null")
        return check_value(path, value, _SCALARS[hint])
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {type(value).__name__} {value!r}")
        if not args:
            kinds = [None] * len(value)
        elif origin is list or args[-1] is Ellipsis:
            kinds = [args[0]] * len(value)
        elif len(value) != len(args):
            raise ConfigError(f"{path}: expected {len(args)} values, got {len(value)}: {list(value)!r}")
        else:
            kinds = list(args)
        items = []
        for i, (v, kind) in enumerate(zip(value, kinds)):
            out = _UNCHECKED if kind is None else _by_hint(f"{path}[{i}]", v, kind)
            items.append(v if out is _UNCHECKED else out)
        return items if origin is list else tuple(items)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        raise ConfigError(f"{path}: expected null or {hint.__name__} fields ({path}.<field>=...), "
                          f"got {type(value).__name__} {value!r}")
    return _UNCHECKED


def _annotations(obj: Any) -> dict[str, Any]:
    """The resolved annotations of a dataclass instance's fields, of a function's keywords or of
    a class's ``__init__`` (a term class); {} where they do not resolve."""
    try:
        if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
            return typing.get_type_hints(type(obj))
        return typing.get_type_hints(obj.__init__ if isinstance(obj, type) else obj)
    except (NameError, TypeError, AttributeError):
        return {}


def _hint(node: Any, part: str, parent: Any) -> Any:
    """The annotation of field ``part`` of dataclass ``node``, or of keyword ``part`` of the
    function of the term whose ``params`` dict ``node`` is (``parent``); None if there is none."""
    if dataclasses.is_dataclass(node):
        return _annotations(node).get(part)
    if _is_term(parent) and node is parent.params and callable(parent.func):
        return _annotations(parent.func).get(part)
    return None


def _convert(path: str, value: Any, current: Any, hint: Any) -> Any:
    """A new value for a config entry: by its annotation where that says enough, else like the
    current value (a None current value takes anything then)."""
    if hint is not None:
        out = _by_hint(path, value, hint)
        if out is not _UNCHECKED:
            return out
    return _coerce(path, value, current) if current is not None else value


def apply_override(roots: dict[str, Any], key: str, value: Any) -> None:
    parts = key.split(".")
    node: Any = roots
    parent: Any = None
    for depth, part in enumerate(parts):
        path = ".".join(parts[: depth + 1])
        names = list(roots) if depth == 0 else _children(node)
        if part not in names:
            where = "" if depth == 0 else f" in {'.'.join(parts[:depth])}"
            hint = "; a new term: +" + path + ".func=module:name" + _required_text(path, parent, parts[depth - 1]) \
                if isinstance(node, dict) and any(_is_term(v) for v in node.values()) else ""
            raise ConfigError(f"unknown config key {path!r}{closest(part, names)}"
                              f"{where} (valid here: {', '.join(names) or 'none'}{hint})")
        last = depth == len(parts) - 1
        if isinstance(node, dict):
            if last:
                node[part] = _convert(path, value, node[part], _hint(node, part, parent))
            else:
                parent, node = node, node[part]
        else:
            current = getattr(node, part)
            if last:
                setattr(node, part, _convert(path, value, current, _hint(node, part, parent)))
            else:
                parent, node = node, current
            if not last and node is None:
                raise ConfigError(f"{path} is not set; it has no fields to override")


def _required_text(path: str, parent: Any, field: str) -> str:
    """`` +<path>.<field>=<value>`` for each field a new term of dict ``parent.<field>`` must be
    given (a reward's weight), for the hint of an unknown term name."""
    kind = _term_dict_type(parent, field)
    return "".join(f" +{path}.{n}=<value>" for n in (_required_names(kind) if kind else []))


def _required_names(kind: type) -> list[str]:
    """The fields of term config class ``kind``, besides func, that have no default (a reward's weight)."""
    return [f.name for f in dataclasses.fields(kind) if f.name not in ("func", "params") and f.init and
            f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]


def apply_overrides(roots: dict[str, Any], overrides: dict[str, Any]) -> None:
    """Apply dotted overrides in order. A key with a leading ``+`` may add a term the config
    lacks, or give an existing one another function (``_add_terms``); otherwise it is the same
    as without. Before, every dict of terms must say its term config class (``check_term_dicts``);
    after, every term's params must fit its function's signature."""
    check_term_dicts(roots)
    for key, value in _add_terms(roots, overrides).items():
        apply_override(roots, key, value)
    _check_terms(roots)


def _is_term(cfg: Any) -> bool:
    """A term config (``wbpose.managers.terms.TermCfg`` or alike): a dataclass with func and params."""
    return dataclasses.is_dataclass(cfg) and not isinstance(cfg, type) and \
        hasattr(cfg, "func") and isinstance(getattr(cfg, "params", None), dict)


def _term_class(hint: Any) -> type | None:
    """The term config class of a ``dict[str, <term config class>]`` annotation, else None."""
    args = typing.get_args(hint) if typing.get_origin(hint) is dict else ()
    kind = args[1] if len(args) == 2 else None
    return kind if isinstance(kind, type) and _is_term_class(kind) else None


def _term_dict_type(parent: Any, field: str) -> type | None:
    """The term config class a dict field of a dataclass holds: by the field's annotation
    (``dict[str, RewardTermCfg]``), or that of a base class where a subclass re-annotates the
    field as a bare ``dict`` (``EnvCfg.rewards`` says what a task's ``rewards: dict`` holds); else,
    where the annotation says nothing, the one class of the terms the dict holds. None where
    none of these tells (a run's params could not rebuild an added term: ``check_term_dicts``)."""
    if not dataclasses.is_dataclass(parent):
        return None
    for klass in type(parent).__mro__:
        if field not in vars(klass).get("__annotations__", {}):
            continue
        try:
            kind = _term_class(typing.get_type_hints(klass).get(field))
        except (NameError, TypeError):  # annotations that do not resolve here: another class may tell
            continue
        if kind is not None:
            return kind
    value = getattr(parent, field, None)
    kinds = {type(v) for v in value.values() if v is not None} if isinstance(value, dict) else set()
    kind = kinds.pop() if len(kinds) == 1 else None
    return kind if kind is not None and _is_term_class(kind) else None


def _is_term_class(kind: type) -> bool:
    """A term config class: a dataclass with ``func`` and ``params`` (``TermCfg`` and its kinds)."""
    return dataclasses.is_dataclass(kind) and {"func", "params"} <= {f.name for f in dataclasses.fields(kind)}


def check_term_dicts(node: Any, prefix: str = "") -> None:
    """ConfigError for a dict of terms whose term config class nothing tells (a bare ``dict``
    annotation over terms of several classes): a run's params rebuild each term they add by that
    class, so such a config would train but not resume or play. Refused as the task is loaded."""
    if isinstance(node, dict):
        for key, value in node.items():
            check_term_dicts(value, f"{prefix}.{key}" if prefix else str(key))
        return
    if not dataclasses.is_dataclass(node) or isinstance(node, type):
        return
    for f in dataclasses.fields(node):
        key, value = f"{prefix}.{f.name}" if prefix else f.name, getattr(node, f.name)
        if isinstance(value, dict) and any(_is_term(v) for v in value.values()) and \
                _term_dict_type(node, f.name) is None:
            kinds = sorted({type(v).__name__ for v in value.values() if v is not None})
            raise ConfigError(f"{key}: annotate the field {f.name}: dict[str, <term config class>] in "
                              f"{type(node).__name__} (its terms are of several classes: {', '.join(kinds)}); "
                              f"a run's params rebuild the terms they add by that class")
        if isinstance(value, dict) or dataclasses.is_dataclass(value):
            check_term_dicts(value, key)


def _term_dict(roots: dict[str, Any], parts: list[str]) -> tuple[dict | None, type | None]:
    """The term dict at ``parts`` (e.g. env.rewards, env.observations.critic.terms) and its kind."""
    if len(parts) < 2:
        return None, None
    parent: Any = roots.get(parts[0])
    for part in parts[1:-1]:
        parent = parent.get(part) if isinstance(parent, dict) else getattr(parent, part, None)
        if parent is None:
            return None, None
    terms = getattr(parent, parts[-1], None) if dataclasses.is_dataclass(parent) else None
    kind = _term_dict_type(parent, parts[-1])
    return (terms, kind) if isinstance(terms, dict) and kind is not None else (None, None)


def _add_terms(roots: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Build the terms that ``+``-keys give a ``func`` to: ``+env.rewards.<name>.func=module:name``
    adds the term where the task lacks it and keeps an existing term's other fields (weight,
    ...) where it has it; its ``params`` (one mapping, or ``params.<key>`` keys, with or without
    ``+``) replace the old ones, each value converted like the function's default.
    ``+<term dict>.<name>=null`` keeps a switched-off added term (a run's params file). Returns
    the other overrides, ``+`` dropped, for the usual checks. Without ``+``, an unknown term
    name stays an unknown key."""
    plain = {k.lstrip("+"): v for k, v in overrides.items()}
    rest = dict(plain)
    for key, value in overrides.items():
        if not key.startswith("+"):
            continue
        key = key[1:]
        parts = key.split(".")
        if parts[-1] != "func":  # +<terms>.<name>=null, or an ordinary key
            terms, _ = _term_dict(roots, parts[:-1])
            if terms is not None and value is None and parts[-1] not in terms:
                terms[parts[-1]] = rest.pop(key)
            continue
        terms, kind = _term_dict(roots, parts[:-2])
        if terms is None:
            raise ConfigError(f"+{key}: {'.'.join(parts[:-2])} is not a dict of terms; '+' adds terms (to a "
                              f"dict field annotated dict[str, <term config class>], e.g. dict[str, RewardTermCfg])")
        whole = ".".join(parts[:-2])
        for k in plain:
            if whole.startswith(k + ".") or k == whole:
                raise ConfigError(f"+{key}: cannot also replace {k} in the same overrides")
        prefix, name = key[: -len("func")], parts[-2]
        func = rest[key] if callable(rest[key]) else resolve_callable(str(rest[key]))
        current = terms.get(name)
        if current is not None and current.func is func:
            continue  # the term as the task has it: its fields go through the usual checks
        rest.pop(key)
        params = _new_params(prefix, rest, func)
        terms[name] = kind(func=func, params=params, **_required_fields(f"+{key}", prefix, rest, kind)) \
            if current is None else dataclasses.replace(current, func=func, params=params)
    return rest


def _required_fields(key: str, prefix: str, rest: dict[str, Any], kind: type) -> dict[str, Any]:
    """The fields without a default that a new term of ``kind`` takes from ``<prefix><field>``
    (taken out of ``rest``): a reward's weight, which a forgotten key must not leave at some
    default (a penalty turned into a bonus). ConfigError naming the key where one is missing."""
    hints = typing.get_type_hints(kind)
    out = {}
    for name in _required_names(kind):
        if prefix + name not in rest:
            raise ConfigError(f"{key}: a new term needs {prefix}{name}=<value> too ({kind.__name__}.{name} "
                              f"has no default)")
        out[name] = _convert(prefix + name, rest.pop(prefix + name), None, hints.get(name))
    return out


def _new_params(prefix: str, rest: dict[str, Any], func: Any) -> dict[str, Any]:
    """A new term's params from ``<prefix>params`` / ``<prefix>params.<key>`` (taken out of
    ``rest``), converted like the defaults of ``func``'s keywords."""
    try:
        defaults = {n: p.default for n, p in inspect.signature(func).parameters.items()
                    if p.default is not inspect.Parameter.empty}
    except ValueError:  # no signature (a builtin)
        defaults = {}
    params: dict[str, Any] = {}
    for k in [k for k in rest if k == prefix + "params" or k.startswith(prefix + "params.")]:
        value = rest.pop(k)
        if k == prefix + "params":
            if not isinstance(value, dict):
                raise ConfigError(f"{k}: expected a mapping, got {value!r}")
            params.update(value)
        else:
            params[k[len(prefix + "params."):]] = value
    hints = _annotations(func)
    return {n: _convert(f"{prefix}params.{n}", v, defaults.get(n), hints.get(n)) for n, v in params.items()}


def _check_terms(node: Any, path: str = "") -> None:
    """Every term's params fit its function (built as ``func(env, **params)``): a missing or
    unknown keyword is named here, not in a traceback when the env is built."""
    for key, term in terms_of(node, path):
        why = params_misfit(term.func, term.params) if callable(term.func) else None
        if why:
            raise ConfigError(f"{key}.params do not fit {callable_name(term.func)}: {why}")


def params_misfit(func: Any, params: dict[str, Any]) -> str | None:
    """Why a term built as ``func(env, **params)`` (a class: ``cls(env, **params)``) would refuse
    ``params``: an unknown keyword, with the closest valid one where the function takes no
    ``**kwargs``, or a missing one; None where they fit or there is no signature to check."""
    try:
        signature = inspect.signature(func)
    except (TypeError, ValueError):  # no signature (a builtin)
        return None
    named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    names = [n for n, p in list(signature.parameters.items())[1:] if p.kind in named]  # after env
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature.parameters.values()):
        unknown = [k for k in params if k not in names]
        if unknown:
            return f"unknown parameter {unknown[0]!r}{closest(unknown[0], names)} " \
                   f"(parameters: {', '.join(names) or 'none'})"
    try:
        signature.bind(None, **params)
    except TypeError as exc:
        return str(exc)
    return None
