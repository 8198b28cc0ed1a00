"""The config tables of ``docs/generators.md``, written from the config classes.

    python -m tools.docs.generators --write docs/generators.md     # (``make docs``)
    python -m tools.docs.generators --check docs/generators.md     # exit 1 when out of date

Each generator's table lists its own keys and the observer keys whose defaults it
changes; the observer's keys, shared by every generator, have one table of their
own. Each table sits between ``<!-- config:NAME:begin -->`` and
``<!-- config:NAME:end -->`` markers; the text around them is left as it is.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from pz_dataset.config import describe, from_dict, to_dict
from pz_dataset.observe.observer import ObserverConfig

__all__ = ["config_table", "observer_table", "render_tables", "update_doc"]

#: generator name -> (module, config class), in the order of the doc's sections
CONFIGS = {"articulated": ("generators.articulated", "ArticulatedConfig"),
           "rigid": ("generators.rigid", "RigidConfig"),
           "test-scene": ("generators.test_scene.config", "TestSceneConfig"),
           "cloth": ("generators.cloth", "ClothConfig")}


def _rows(entries: list[tuple[str, str, str]]) -> list[str]:
    head = ["| key | default | meaning |", "| --- | --- | --- |"]
    return head + [f"| `{k}` | `{d}` | {h.replace('|', '/')} |" for k, d, h in entries]


def observer_table() -> str:
    """Every ``observer.*`` key with the observer's own defaults."""
    return "\n".join(_rows([(f"observer.{k}", d, h) for k, d, h in describe(ObserverConfig)]))


def _flat(data: dict, prefix: str = "") -> dict[str, str]:
    """Dotted key -> JSON value of a nested config dict."""
    out = {}
    for k, v in data.items():
        if isinstance(v, dict) and k != "split_fractions":
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = json.dumps(v)
    return out


def config_table(config_cls: type) -> str:
    """A generator's keys, and the observer keys whose defaults differ from the observer's.

    A config with a default preset (``DEFAULT_PRESET``: rigid's ``kubric``) shows the
    values a config read without one gets (what ``pz generate`` uses) and, in a second
    column, the fields' own defaults where they differ (the ``tabletop`` preset)."""
    shared = {f"observer.{k}": d for k, d, _ in describe(ObserverConfig)}
    rows = describe(config_cls)
    preset = getattr(config_cls, "DEFAULT_PRESET", None)
    if preset is None:
        keep = [(k, d, h) for k, d, h in rows
                if not k.startswith("observer.") or shared.get(k) != d]
        return "\n".join(_rows(keep))
    read = _flat(to_dict(from_dict(config_cls, {})))
    head = ["| key | default (preset `" + preset + "`) | fields' default (`tabletop`) | meaning |",
            "| --- | --- | --- | --- |"]
    lines = []
    for k, d, h in rows:
        r = read.get(k, d)
        if k.startswith("observer.") and shared.get(k) == d == r:
            continue
        lines.append(f"| `{k}` | `{r}` | {'' if r == d else f'`{d}`'} | "
                     f"{h.replace('|', '/')} |")
    return "\n".join(head + lines)


def render_tables() -> dict[str, str]:
    import importlib

    tables = {"observer": observer_table()}
    for name, (module, cls) in CONFIGS.items():
        tables[name] = config_table(getattr(importlib.import_module(module), cls))
    return tables


def update_doc(text: str, tables: dict[str, str]) -> str:
    """``text`` with every marked table replaced.

    Raises:
        ValueError: a table's markers are missing.
    """
    for name, table in tables.items():
        pattern = re.compile(rf"(<!-- config:{re.escape(name)}:begin -->).*?(<!-- "
                             rf"config:{re.escape(name)}:end -->)", re.S)
        if not pattern.search(text):
            raise ValueError(f"no <!-- config:{name}:begin/end --> markers in the doc")
        text = pattern.sub(lambda m, t=table: f"{m.group(1)}\n{t}\n{m.group(2)}", text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.docs.generators", description=__doc__)
    ap.add_argument("doc", type=Path)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="rewrite the tables in place")
    mode.add_argument("--check", action="store_true", help="exit 1 when a table is stale")
    args = ap.parse_args(argv)
    old = args.doc.read_text()
    new = update_doc(old, render_tables())
    if args.check:
        if new != old:
            print(f"{args.doc}: config tables are out of date; run python -m tools.docs.generators "
                  f"--write {args.doc}", file=sys.stderr)
            return 1
        return 0
    if new != old:
        from pz_dataset.files import write_text_atomic

        write_text_atomic(args.doc, new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
