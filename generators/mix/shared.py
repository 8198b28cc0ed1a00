"""Config values given once for every generator of a mix.

``pz generate mix --set observer.camera.height=64`` (a key without a generator) and a
``--config`` file's keys outside the generators' sections go to every part's config;
a generator's own key (``--set cloth.observer.camera.height=128``, a ``[cloth]``
section) overrides them. Every generator's config derives from
:class:`generators.contract.GeneratorConfig`, so its keys (``num_frames``, ``fps``,
``observer.*``, ``split_fractions``) exist everywhere; any other key given without a
generator must exist in every generator of the mix, else it is refused, naming the key
and the generator that lacks it.

Order, later wins: defaults < the mix's split fractions < shared file values < shared
``--set`` < the generator's section < the generator's ``--set``.
"""

from __future__ import annotations

import dataclasses
import functools
import typing
from typing import Any

from pz_dataset.config import ConfigError, did_you_mean

__all__ = ["check_shared", "dotted_keys", "find_key", "merge_sections"]


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _section(cls: type, name: str) -> type | None:
    """The dataclass type of field ``name`` of ``cls`` (a nested section), else None."""
    tp = _hints(cls).get(name)
    if typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp if isinstance(tp, type) and dataclasses.is_dataclass(tp) else None


def merge_sections(cls: type, dst: dict[str, Any], src: dict[str, Any]) -> dict[str, Any]:
    """Merge config values ``src`` into ``dst`` in place: a nested section (a dataclass
    field of ``cls``) key by key, any other value whole (a dict-valued setting such as
    ``split_fractions`` is replaced, never mixed with the one below it); returns ``dst``."""
    for k, v in src.items():
        sub = _section(cls, k)
        if sub is not None and isinstance(v, dict) and isinstance(dst.get(k), dict):
            merge_sections(sub, dst[k], v)
        else:
            dst[k] = v
    return dst


def find_key(cls: type, dotted: str) -> tuple[str, list[str]] | None:
    """None where config class ``cls`` has the dotted key (down through its nested
    sections; below a field that is no section the rest is the value's business), else
    the first part it lacks and the names known at that level."""
    parts = dotted.strip().split(".")
    for i, name in enumerate(parts):
        names = [f.name for f in dataclasses.fields(cls)]
        if name not in names:
            return ".".join(parts[:i + 1]), names
        sub = _section(cls, name)
        if sub is None:
            return None
        cls = sub
    return None


def dotted_keys(cls: type | None, data: dict[str, Any], where: str = "") -> list[str]:
    """The dotted keys of nested values ``data``, down through the nested sections of
    config class ``cls`` (a value of a field that is no section, or of a key ``cls``
    lacks, is a leaf)."""
    out = []
    for k, v in data.items():
        key = f"{where}.{k}" if where else str(k)
        sub = _section(cls, str(k)) if cls is not None else None
        out += dotted_keys(sub, v, key) if sub is not None and isinstance(v, dict) else [key]
    return out


def check_shared(key: str, generators: dict[str, type], *, item: str | None = None) -> None:
    """Refuse a key given once for every generator of a mix (``generators``: name ->
    config class) that one of them lacks; ``item`` is the ``--set KEY=VALUE`` it came
    from (None: a config file's key outside the generators' sections).

    Raises:
        ConfigError: naming the key and the first generator without it, and the
            generators that have it (name one of them) or, where none has it, the
            closest key or generator.
    """
    for generator, cls in generators.items():
        lack = find_key(cls, key)
        if lack is None:
            continue
        part, known = lack
        given = f"--set {item!r}" if item is not None else \
            f"config key {key!r} (outside the generators' sections)"
        head = (f"{given}: a key without a generator goes to every generator of the mix, "
                f"and {generator} has no config key {key!r}")
        have = [g for g, c in generators.items() if find_key(c, key) is None]
        if have:
            how = (f"--set {have[0]}.{item}" if item is not None
                   else f"a [{have[0]}] section")
            raise ConfigError(f"{head} ({', '.join(have)} {'has' if len(have) == 1 else 'have'}"
                              f" it: name the generator, e.g. {how})")
        first = key.split(".", 1)[0]
        if "." in part:  # a section every generator has, a key in it none has
            raise ConfigError(f"{head}{did_you_mean(part.rsplit('.', 1)[-1], known)}")
        raise ConfigError(f"{head}, nor is {first!r} a generator of the mix "
                          f"({', '.join(generators)}){did_you_mean(first, generators)}; every "
                          "generator has num_frames, fps, observer.* and split_fractions, "
                          "any other key needs "
                          "GENERATOR.KEY=VALUE")
