"""Dataclass configs: from files and ``key=value`` overrides, to JSON, with clear errors.

Every generator and every trainer has one dataclass config. Field docstrings are
the comment line above each field (``#: ...``); they become CLI help via
:func:`describe`.

A field's rules ride on its type, with ``Annotated`` (:class:`Rule`):
``throw_probability: Probability = 0.5``, ``size_m: PositiveRange = (0.1, 0.3)``.
:func:`from_dict`, so :func:`load_config`, checks them for every config it builds,
before the config's own ``validate()`` (the checks across fields), and
:func:`check_values` checks a config built in Python (each ``validate()`` of a
top-level config calls it). A broken rule is a :class:`ConfigError` naming the
dotted key and the value: ``rigid.throw_probability: 1.5 is not a probability in
[0, 1]``.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import inspect
import json
import math
import tomllib
import types
import typing
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pz_dataset.errors import UsageError

C = TypeVar("C")

__all__ = ["DISTRIBUTION", "DISTRIBUTION_TOLERANCE", "FRACTION", "NON_NEGATIVE", "OMIT_DEFAULT",
           "ORDERED", "POSITIVE", "PROBABILITY", "ConfigError", "Fraction", "FractionRange",
           "NonNegative", "NonNegativeInt", "NonNegativeRange", "Positive", "PositiveInt",
           "PositiveRange", "Probability", "ProbabilityRange", "Range", "Rule", "at_least",
           "between", "check_values", "config_diff", "deep_merge", "default_config", "describe",
           "did_you_mean",
           "from_dict", "keys_in", "load_config", "load_config_data", "read_config_file",
           "to_dict"]


class ConfigError(UsageError, ValueError):
    """A config file or override is wrong; the message says which key and why."""


# -- the rules a value follows ----------------------------------------------------------------

#: how far the entries of a probability list may sum from 1
DISTRIBUTION_TOLERANCE = 1e-6


@dataclasses.dataclass(frozen=True)
class Rule:
    """A rule a config value follows, attached to its field's type with ``Annotated``
    (``Annotated[float, PROBABILITY]``, or an alias such as :data:`Probability`).

    Attributes:
        text: the rule in words (``"a probability in [0, 1]"``).
        problem: what is wrong with a value, in the words that follow its key in an
            error (``"1.5 is not a probability in [0, 1]"``); None when it is fine.
    """

    text: str
    problem: Callable[[Any], str | None]


def _show(value: Any) -> str:
    """A value as the user wrote it: JSON (tuples as lists), else its repr."""
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _entries(value: Any) -> list[Any]:
    """The numbers a rule looks at: a dict's values, a list's entries, or the value."""
    if isinstance(value, dict):
        return list(value.values())
    return list(value) if isinstance(value, list | tuple) else [value]


def _each(text: str, ok: Callable[[Any], bool]) -> Rule:
    """A rule every number of a value follows (a scalar, each end of a range, each entry)."""

    def problem(value: Any) -> str | None:
        for x in _entries(value):
            try:
                good = not isinstance(x, bool) and bool(ok(x))
            except TypeError:  # (a value built in Python, of the wrong type)
                good = False
            if not good:
                if isinstance(value, dict | list | tuple):
                    return f"{_show(value)} has an entry that is not {text}: {_show(x)}"
                return f"{_show(value)} is not {text}"
        return None

    return Rule(text, problem)


def at_least(low: float) -> Rule:
    """The rule ``>= low`` (for a count: ``at_least(1)``)."""
    return _each(f">= {low:g}", lambda x: x >= low)


def between(low: float, high: float, *, high_open: bool = False) -> Rule:
    """The rule ``low <= x <= high`` (``high_open``: ``x < high``)."""
    if high_open:
        return _each(f"in [{low:g}, {high:g})", lambda x: low <= x < high)
    return _each(f"in [{low:g}, {high:g}]", lambda x: low <= x <= high)


def keys_in(names: Iterable[str]) -> Rule:
    """The rule that a dict's keys are among ``names``."""
    known = tuple(names)

    def problem(value: Any) -> str | None:
        bad = [k for k in value if k not in known] if isinstance(value, dict) else []
        if not bad:
            return None
        hint = did_you_mean(str(bad[0]), known)
        return f"unknown key {bad[0]!r} in {_show(value)}{hint}; known: {', '.join(known)}"

    return Rule(f"keys among {', '.join(known)}", problem)


def _ordered(value: Any) -> str | None:
    try:
        lo, hi = value
        if lo <= hi:
            return None
    except (TypeError, ValueError):
        return f"{_show(value)} is not a range [low, high]"
    return f"low {_show(lo)} > high {_show(hi)} (a range is [low, high])"


def _distribution(value: Any) -> str | None:
    entries = _entries(value)
    try:
        negative = [x for x in entries if x < 0]
        total = math.fsum(entries)
    except TypeError:
        return f"{_show(value)} is not a list of probabilities"
    if negative:
        return f"{_show(value)} has a negative entry: {_show(negative[0])} (probabilities are " \
            ">= 0)"
    if not abs(total - 1) <= DISTRIBUTION_TOLERANCE:
        return f"{_show(value)} must sum to 1, not {total:.6g} (the probability of each choice)"
    return None


#: > 0 (a size, a count, a step); for a range or a list: each entry
POSITIVE = _each("> 0", lambda x: x > 0)
#: >= 0
NON_NEGATIVE = at_least(0)
#: in [0, 1], a probability
PROBABILITY = _each("a probability in [0, 1]", lambda x: 0 <= x <= 1)
#: in [0, 1], a fraction of something
FRACTION = between(0, 1)
#: ``[low, high]`` with low <= high
ORDERED = Rule("a range [low, high] with low <= high", _ordered)
#: entries >= 0 that sum to 1 (within :data:`DISTRIBUTION_TOLERANCE`): the probability of
#: each choice (a list) or of each name (a dict's values)
DISTRIBUTION = Rule("probabilities >= 0 that sum to 1", _distribution)

#: a probability, in [0, 1]
Probability = Annotated[float, PROBABILITY]
#: a number > 0
Positive = Annotated[float, POSITIVE]
#: an integer >= 1
PositiveInt = Annotated[int, POSITIVE]
#: a number >= 0
NonNegative = Annotated[float, NON_NEGATIVE]
#: an integer >= 0
NonNegativeInt = Annotated[int, NON_NEGATIVE]
#: a range ``[low, high]``, low <= high
Range = Annotated[tuple[float, float], ORDERED]
#: a range of numbers > 0
PositiveRange = Annotated[tuple[float, float], ORDERED, POSITIVE]
#: a range of numbers >= 0
NonNegativeRange = Annotated[tuple[float, float], ORDERED, NON_NEGATIVE]
#: a range of probabilities, within [0, 1]
ProbabilityRange = Annotated[tuple[float, float], ORDERED, PROBABILITY]
#: a fraction, in [0, 1]
Fraction = Annotated[float, FRACTION]
#: a range of fractions, within [0, 1]
FractionRange = Annotated[tuple[float, float], ORDERED, FRACTION]


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    """The type hints of a dataclass, ``Annotated`` rules kept (once per class)."""
    return typing.get_type_hints(cls, include_extras=True)


def _rules(tp: Any, value: Any) -> list[Rule]:
    """The rules of type ``tp`` that apply to ``value`` (none for None of an optional)."""
    origin = typing.get_origin(tp)
    if origin is Annotated:
        return [m for m in tp.__metadata__ if isinstance(m, Rule)]
    if origin in (typing.Union, types.UnionType) and value is not None:
        return [r for a in typing.get_args(tp) for r in _rules(a, value)]
    return []


def check_values(config: Any, *, where: str = "") -> None:
    """Check every value of a config dataclass, nested ones too, against its type's rules.

    Args:
        config: a config dataclass instance.
        where: the dotted key of ``config`` itself ("" for a top-level config).

    Raises:
        ConfigError: ``<dotted key>: <what is wrong>``, for the first value that breaks
            a rule.
    """
    hints = _hints(type(config))
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        key = _join(where, f.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            check_values(value, where=key)
            continue
        for rule in _rules(hints.get(f.name), value):
            problem = rule.problem(value)
            if problem is not None:
                raise ConfigError(f"{key}: {problem}")


def did_you_mean(name: str, known: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the known name closest to ``name``, else ``""``."""
    close = difflib.get_close_matches(name, list(known), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def config_diff(old: Any, new: Any, *, limit: int = 3, where: str = "") -> list[str]:
    """The dotted keys whose values differ between two config dicts, as ``key: old ->
    new`` (at most ``limit``, in key order; a key one side lacks shows as ``(none)``)."""
    out: list[str] = []
    missing = object()
    if isinstance(old, dict) and isinstance(new, dict):
        for k in sorted(set(old) | set(new), key=str):
            if len(out) >= limit:
                break
            a, b = old.get(k, missing), new.get(k, missing)
            if isinstance(a, dict) and isinstance(b, dict):
                out += config_diff(a, b, limit=limit - len(out), where=_join(where, str(k)))
            elif a != b:
                shown = ["(none)" if v is missing else _show(v) for v in (a, b)]
                out.append(f"{_join(where, str(k))}: {shown[0]} -> {shown[1]}")
    elif old != new:
        out.append(f"{where or '(config)'}: {_show(old)} -> {_show(new)}")
    return out[:limit]


def load_config(cls: type[C], *, file: str | Path | None = None,
                overrides: list[str] | None = None, base: dict[str, Any] | None = None,
                where: str = "") -> C:
    """Build a config dataclass from defaults, a JSON/TOML file and ``key=value`` overrides.

    Later sources win: defaults < ``base`` < ``file`` < ``overrides``. Nested
    dataclasses are addressed with dots (``camera.fov_deg=[40, 60]``). Values
    of overrides are parsed as JSON when they parse, else taken as strings.

    Args:
        where: the dotted key of the whole config where it is part of a larger one
            (``pz generate mix``'s ``rigid``), named in every error.

    Raises:
        ConfigError: unknown key, wrong type, a value that breaks its rule (a
            probability outside [0, 1], ...), unreadable file.
    """
    return from_dict(cls, load_config_data(file=file, overrides=overrides, base=base),
                     where=where)


def default_config(cls: type[C]) -> C:
    """The config a command gets with no file and no ``--set``: ``from_dict(cls, {})``,
    the fields' defaults under the class's default preset where it has one (rigid:
    ``kubric``), unlike ``cls()``, which keeps the fields' defaults."""
    return from_dict(cls, {})


def load_config_data(*, file: str | Path | None = None, overrides: list[str] | None = None,
                     base: dict[str, Any] | None = None) -> dict[str, Any]:
    """The merged ``base`` < ``file`` < ``overrides`` dict of :func:`load_config`, before
    it becomes a dataclass (for a caller that picks the class from a key of it).

    Raises:
        ConfigError: unreadable file, an override that is not ``key=value``.
    """
    data: dict[str, Any] = dict(base or {})
    if file is not None:
        deep_merge(data, read_config_file(file))
    for item in overrides or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        node = data
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: {p!r} is not a section")
        node[parts[-1]] = value
    return data


def from_dict(cls: type[C], data: dict[str, Any], *, where: str = "") -> C:
    """Build ``cls`` from a dict, checking keys, types and the rules of the values
    (:func:`check_values`), then the config's own ``validate()``.

    Raises:
        ConfigError: naming the dotted key (``where`` + the key) and what is wrong.
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where or cls.__name__}: expected a table/object, got {data!r}")
    data = _with_preset(cls, data, where)
    hints = _hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names, key=str)
    if unknown:
        hint = did_you_mean(str(unknown[0]), names)
        raise ConfigError(f"unknown config key {_join(where, str(unknown[0]))!r} for "
                          f"{cls.__name__}{hint}" + ("" if hint else
                                                    f"; known keys: {', '.join(sorted(names))}"))
    kwargs = {k: _coerce(hints[k], v, _join(where, k)) for k, v in data.items()}
    try:
        obj = cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from exc
    check_values(obj, where=where)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        try:
            validate()
        except ValueError as exc:
            raise ConfigError(f"{where or cls.__name__}: {exc}") from exc
    return obj


def _with_preset(cls: type, data: dict[str, Any], where: str) -> dict[str, Any]:
    """``data`` over the values of the preset it names, for a config class with
    ``PRESETS`` (name -> nested dict of values, a ``preset`` field choosing one): the
    preset's values first, then every key of ``data`` over them (so a key given with a
    preset still wins), nested sections merged key by key (:func:`deep_merge`). A dict
    that names no preset gets the class's ``DEFAULT_PRESET`` when it has one, and the
    result names it (so that the config records which preset it came from).

    Raises:
        ConfigError: a preset that is not one of ``PRESETS`` (naming the known ones).
    """
    presets = getattr(cls, "PRESETS", None)
    if not presets:
        return data
    default = getattr(cls, "DEFAULT_PRESET", None)
    if "preset" not in data and default is not None:
        data = {"preset": default, **data}
    if "preset" not in data or not isinstance(data["preset"], str):
        return data  # (no preset named: the defaults; a non-string fails its coercion)
    name = data["preset"]
    if name not in presets:
        raise ConfigError(f"{_join(where, 'preset')}: unknown preset {name!r}; known presets: "
                          f"{', '.join(presets)}{did_you_mean(name, presets)}")
    return deep_merge(json.loads(json.dumps(presets[name])), data)


#: ``dataclasses.field(metadata=OMIT_DEFAULT)``: :func:`to_dict` leaves the field out
#: while it has its default value, so adding an opt-in setting (one that changes how
#: a result is computed, not the result) leaves every earlier config dict, and the
#: ``config`` in earlier episodes' metadata, as it was
OMIT_DEFAULT = {"omit_default": True}


def to_dict(config: Any) -> dict[str, Any]:
    """JSON-ready dict of a config dataclass (tuples become lists), without the
    :data:`OMIT_DEFAULT` fields that have their default value."""
    out = dataclasses.asdict(config)
    _drop_omitted_defaults(config, out)
    return json.loads(json.dumps(out))


def _drop_omitted_defaults(config: Any, out: dict[str, Any]) -> None:
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if f.metadata.get("omit_default") and value == _default(f):
            del out[f.name]
        elif dataclasses.is_dataclass(value) and isinstance(out.get(f.name), dict):
            _drop_omitted_defaults(value, out[f.name])


def describe(cls: type) -> list[tuple[str, str, str]]:
    """``(key, default, help)`` for every field, nested ones with dotted keys."""
    out = []
    comments = _field_comments(cls)
    for f in dataclasses.fields(cls):
        default = _default(f)
        if dataclasses.is_dataclass(default):
            for key, d, h in describe(type(default)):
                out.append((f"{f.name}.{key}", d, h))
        else:
            out.append((f.name, json.dumps(default), comments.get(f.name, "")))
    return out


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None


def _field_comments(cls: type) -> dict[str, str]:
    """``#:`` comments of the fields of ``cls`` and of the dataclasses it inherits from."""
    out: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if dataclasses.is_dataclass(klass):
            out.update(_own_field_comments(klass))
    return out


def _own_field_comments(cls: type) -> dict[str, str]:
    try:
        lines = inspect.getsource(cls).splitlines()
    except (OSError, TypeError):
        return {}
    out, pending = {}, []
    for line in lines:
        s = line.strip()
        if s.startswith("#:"):
            pending.append(s[2:].strip())
        elif ":" in s and not s.startswith(("#", "def ", "class ", "@", '"')):
            name = s.split(":", 1)[0].strip()
            if name.isidentifier() and pending:
                out[name] = " ".join(pending)
            pending = []
        else:
            pending = []
    return out


def read_config_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML (``.toml``) or JSON (any other suffix) file into a dict; the one
    config-file reader of the toolkit (ConfigError names the file).

    A config file may come from anyone: at most 16 MiB, JSON parsed by
    :func:`pz_dataset.untrusted.load_json` (no NaN, 64-bit integers, bounded nesting)
    and TOML held to the same nesting bound and to finite numbers."""
    from pz_dataset.untrusted import MAX_JSON_DEPTH, MalformedJSON, json_depth_ok, load_json

    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(_MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(f"cannot read config file {path}: {exc}") from exc
    if len(raw) > _MAX_CONFIG_BYTES:
        raise ConfigError(f"config file {path} is larger than {_MAX_CONFIG_BYTES:,} bytes")
    kind = path.suffix[1:] or "JSON"
    try:
        if path.suffix != ".toml":
            data = load_json(raw, f"config file {path}")
        else:
            data = tomllib.loads(raw.decode("utf-8"))
            if not json_depth_ok(data):
                raise ConfigError(f"config file {path}: nested more than {MAX_JSON_DEPTH} "
                                  "levels deep")
            _check_finite(data, str(path))
    except MalformedJSON as exc:
        raise ConfigError(str(exc)) from None
    except RecursionError:
        raise ConfigError(f"config file {path}: nested too deeply") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} is not valid {kind}: {exc}") from exc
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: the top level must be a table/object")
    return data


#: the largest config file read [bytes]
_MAX_CONFIG_BYTES = 16 << 20


def _check_finite(value: Any, where: str) -> None:
    """Refuse NaN and infinities anywhere in a parsed TOML document."""
    stack = [value]
    while stack:
        v = stack.pop()
        if isinstance(v, dict):
            stack.extend(v.values())
        elif isinstance(v, list):
            stack.extend(v)
        elif isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(f"config file {where}: {v} is not a finite number")


def deep_merge(dst: dict[str, Any], src: dict[str, Any]) -> dict[str, Any]:
    """Merge ``src`` into ``dst`` in place, key by key: a table in both merges recursively,
    any other value of ``src`` replaces ``dst``'s; returns ``dst``. The one config merge
    (config files onto defaults, test overrides onto small configs)."""
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            deep_merge(dst[k], v)
        else:
            dst[k] = v
    return dst


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _coerce(tp: Any, value: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is Annotated:  # (its rules are checked on the whole config: check_values)
        return _coerce(args[0], value, key)
    if dataclasses.is_dataclass(tp):
        return from_dict(tp, value, where=key)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{key}: bad value {value!r}")
    if origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{key}: {value!r} is not one of {list(args)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, key) for v in value)
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(a, v, key) for a, v in zip(args, value, strict=True))
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        return [_coerce(args[0], v, key) for v in value] if args else list(value)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected an object, got {value!r}")
        if len(args) == 2:  # (each value checked and coerced as the type says)
            return {k: _coerce(args[1], v, f"{key}.{k}") for k, v in value.items()}
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(value):  # json reads NaN and Infinity; no setting means them
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    return value
