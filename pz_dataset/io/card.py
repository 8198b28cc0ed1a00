"""The dataset card: ``README.md`` in every dataset folder.

A Hugging Face Hub dataset card (YAML front matter, then Markdown), written by the
writer after every manifest update and by ``pz repair``, from what the folder
already knows: ``info.json`` (license, counts, generator config keys and versions,
creation facts), the manifest's entries (splits, sizes), ``stats.json`` and the
schema (:data:`pz_dataset.schema.EPISODE_FIELDS`: dtypes, shapes, units). The full
generator configs are not repeated: the card links ``info.json``, which holds them.
Nothing in it is read back by the toolkit except ``pz_fingerprint`` in the front
matter, which ``pz validate`` compares with the manifest's fingerprint.

The front matter's ``configs`` block (the Hub's card spec: one ``default`` config
whose ``data_files`` name one file per split) points at the episode index written
beside the card (:func:`index_files`: ``index/<split>.jsonl``, one JSON line per
episode), so the Hub's viewer and ``datasets.load_dataset`` show the episodes of
each split; the arrays are read with ``pz_dataset``. The card depends on the
listed episodes only (no dates, no revision counters), so the same episodes give the
same card, byte for byte.

The license is ``info.json``'s ``license`` key (an SPDX id, as the Hub's card
metadata takes it) if set, else :data:`DEFAULT_LICENSE`, the toolkit's.

Every string that comes from the folder (its name, ``info.json``, the manifest) is
data and is escaped for where it goes (:mod:`pz_dataset.markdown`): a YAML scalar in
the front matter, a code span, Markdown text or a table cell, HTML text, or a JSON
block in a fence it cannot close; so a subtype, a config key or a license cannot add
a row, a key, a heading, a link or HTML.
"""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from collections.abc import Mapping

from pz_dataset.io.layout import CARD_FILE, INDEX_DIR, INFO_FILE, Location, dumps_line
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.metadata import DatasetInfo
from pz_dataset.io.stats import STATS_FEATURES, Moments
from pz_dataset.markdown import code_span, escape_markdown, yaml_scalar
from pz_dataset.schema import DIMENSIONS, EPISODE_FIELDS, FORMAT_VERSION, Split

__all__ = ["CARD_FILE", "CITATION", "DEFAULT_LICENSE", "card_fingerprint", "hub_splits",
           "index_files", "index_problems", "index_row", "render_card"]

#: the license of datasets whose info.json names none: the toolkit's (pyproject.toml)
DEFAULT_LICENSE = "apache-2.0"

#: BibTeX of the paper the dataset belongs to (shared/paper: title and authors)
CITATION = """\
@misc{duisterhof2026pointzero,
  title  = {PointZero: 3D Point Track Completion for Learning Transferable 3D Dynamics},
  author = {Duisterhof, Bardienus P. and Zhang, Kaifeng and Hung, Adam and Wen, Bowen and
            Birchfield, Stan and Li, Yunzhu and Ramanan, Deva and Ichnowski, Jeffrey},
  year   = {2026},
  note   = {Preprint}
}"""

#: a split name the Hub takes (and a plain YAML word, and a file name): other splits get no
#: index file and no data_files line (the arrays and pz_dataset still have them)
_HUB_SPLIT = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")

_FINGERPRINT = re.compile(r"^pz_fingerprint:\s*'?(sha256:[0-9a-f]{64})'?\s*$", re.MULTILINE)


def card_fingerprint(text: str) -> str | None:
    """The dataset fingerprint a card was written for (None: not one of ours, or one
    written before cards named it)."""
    if not text.startswith("---\n"):
        return None
    front = text[4:].split("\n---", 1)[0]
    m = _FINGERPRINT.search(front)
    return m.group(1) if m else None


def _escaped_facts(info: DatasetInfo) -> DatasetInfo:
    """A copy of ``info`` whose facts shown as text (format version, frame count,
    creation facts) are Markdown-escaped, each on one line."""
    md = escape_markdown
    created = info.created if isinstance(info.created, dict) else {}
    return dataclasses.replace(
        info, format_version=md(info.format_version), num_frames=md(info.num_frames),
        created={k: md(v) for k, v in created.items()})


def _size_category(n: int) -> str:
    for limit, name in ((1_000, "n<1K"), (10_000, "1K<n<10K"), (100_000, "10K<n<100K"),
                        (1_000_000, "100K<n<1M")):
        if n < limit:
            return name
    return "n>1M"


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _stat_cell(values: list[float]) -> str:
    return ", ".join(_fmt(v) for v in values)


def hub_splits(entries: list[ManifestEntry]) -> list[str]:
    """The splits that get an index file and a ``data_files`` line: the schema's
    (train, val, test) first, then any other whose name the Hub takes as a split
    name (:data:`_HUB_SPLIT`), each only where it has episodes."""
    present = {e.split for e in entries}
    known = [s.value for s in Split if s.value in present]
    other = sorted(s for s in present - set(known) if _HUB_SPLIT.fullmatch(s) and s != "all")
    return known + other


def index_files(entries: list[ManifestEntry]) -> dict[str, str]:
    """The per-split episode index the card's ``configs`` block points at: relative
    path (``index/<split>.jsonl``) -> text, one JSON line per episode in episode-id
    order (the manifest's columns but ``shard``, which follows the worker count and
    shard size: the index is the same for the same episodes), so the Hub's viewer and
    ``datasets.load_dataset`` read a table of episodes per split. The arrays stay in
    the shards."""
    out = {}
    for split in hub_splits(entries):
        rows = sorted((e for e in entries if e.split == split), key=lambda e: e.episode_id)
        out[f"{INDEX_DIR}/{split}.jsonl"] = "".join(dumps_line(index_row(e)) + "\n"
                                                    for e in rows)
    return out


def index_row(entry: ManifestEntry) -> dict[str, object]:
    """One line of an index file: the manifest entry's columns but ``shard``."""
    return {k: v for k, v in entry.to_dict().items() if k != "shard"}


def index_problems(loc: Location, entries: list[ManifestEntry]) -> list[str]:
    """What is wrong with the folder's ``index/`` files (empty: each split's file is
    there and lists the manifest's episodes, byte for byte)."""
    problems = []
    for path, text in index_files(entries).items():
        parts = path.split("/")
        if not loc.exists(*parts):
            problems.append(f"no {path}")
        elif loc.read_text(*parts) != text:
            problems.append(f"{path} does not list the manifest's episodes")
    return problems


def _front_matter(info: DatasetInfo, entries: list[ManifestEntry], *, name: str,
                  license_id: str, fingerprint: str) -> list[str]:
    lines = [
        "---",
        f"license: {yaml_scalar(license_id)}",
        f"pretty_name: {yaml_scalar(f'PointZero {name}')}",
        "task_categories:",
        "- robotics",
        "tags:",
        "- pointzero",
        "- 3d-point-tracking",
        "- rgb-d",
        f"size_categories: {_size_category(len(entries))}",
    ]
    splits = hub_splits(entries)
    if splits:  # the Hub's dataset card spec: configs -> config_name, data_files
        lines += ["configs:", "- config_name: default", "  data_files:"]
        for split in splits:  # names checked by _HUB_SPLIT: plain YAML words
            lines += [f"  - split: {split}", f"    path: {INDEX_DIR}/{split}.jsonl"]
    lines += [f"pz_format_version: '{info.format_version}'",
              f"pz_fingerprint: '{fingerprint}'", "---"]
    return lines


def render_card(info: DatasetInfo, entries: list[ManifestEntry], stats: Mapping[str, Moments],
                *, name: str, fingerprint: str) -> str:
    """The text of ``README.md`` for a dataset folder called ``name``."""
    license_id = str(info.extra.get("license") or DEFAULT_LICENSE)
    info = _escaped_facts(info)
    lines = _front_matter(info, entries, name=name, license_id=license_id,
                          fingerprint=fingerprint)
    lines += [
        "",
        f"# PointZero dataset {code_span(name)}",
        "",
        (f"{len(entries)} episodes, {info.num_frames} frames, of synthetic RGB-D observations "
         "with exact dense 3D point tracks, for 3D point track completion (PointZero). "
         f"Episode format {info.format_version} (this toolkit writes {FORMAT_VERSION}); "
         f"written by pointzero-toolkit {info.created.get('pz_version', '?')}; fingerprint "
         f"`{fingerprint}`. This card, `stats.json` and `{INDEX_DIR}/` are rewritten by the "
         "toolkit whenever episodes are added, and by `pz repair`."),
        "",
        "## License",
        "",
        code_span(license_id) + (" (the toolkit's license; set `license` in `info.json` "
                                 "to change it)" if "license" not in info.extra else ""),
        "",
        "## How to load",
        "",
        "```python",
        "import pz_dataset",
        "",
        'ds = pz_dataset.open("path/to/this/folder")   # or "hf://datasets/<org>/<name>", "s3://..."',
        'train = ds.filter(split="train")',
        "ep = train[0]",
        "ep.tracks          # (T, N, 3) float32, metres, world frame",
        'ep.meta["config"]  # the generator config that made it',
        "```",
        "",
        "`pip install pointzero-toolkit`; `hf://` needs `huggingface_hub` "
        "(`pip install 'pointzero-toolkit[hf]'`). Check the folder with `pz validate`, "
        "summarize it with `pz info`. The Hub's viewer and `datasets.load_dataset` read "
        f"the episode index (`{INDEX_DIR}/<split>.jsonl`: one row per episode, the "
        "manifest's columns but `shard`), not the arrays.",
        "",
    ]
    lines += _splits(entries) + _categories(entries) + _sizes(entries) + _features()
    lines += _stats(stats) + _generators(info)
    lines += ["## Citation", "", "```bibtex", CITATION, "```", ""]
    return "\n".join(lines)


def _sizes(entries: list[ManifestEntry]) -> list[str]:
    """The episode sizes, as the manifest gives them: the configs' summary."""
    if not entries:
        return []
    out = ["## Episode sizes", "", "| size | meaning | min | max |", "| --- | --- | ---: | ---: |"]
    for d, meaning in DIMENSIONS.items():
        values = [getattr(e, d) for e in entries]
        out.append(f"| `{d}` | {meaning} | {min(values)} | {max(values)} |")
    return [*out, ""]


def _splits(entries: list[ManifestEntry]) -> list[str]:
    eps: Counter[str] = Counter(e.split for e in entries)
    frames: Counter[str] = Counter()
    for e in entries:
        frames[e.split] += e.T
    order = [s.value for s in Split] + sorted(set(eps) - {s.value for s in Split})
    out = ["## Splits", "", "| split | episodes | frames |", "| --- | ---: | ---: |"]
    out += [f"| {escape_markdown(s)} | {eps[s]} | {frames[s]} |" for s in order if eps[s]]
    if not entries:
        out.append("| (none yet) | 0 | 0 |")
    return [*out, ""]


def _categories(entries: list[ManifestEntry]) -> list[str]:
    by: Counter[tuple[str, str]] = Counter((e.category, e.subtype) for e in entries)
    splits: dict[tuple[str, str], Counter[str]] = {}
    for e in entries:
        splits.setdefault((e.category, e.subtype), Counter())[e.split] += 1
    out = ["## Categories and subtypes", "", "| category | subtype | episodes | by split |",
           "| --- | --- | ---: | --- |"]
    for (cat, sub), n in sorted(by.items()):
        per = ", ".join(f"{escape_markdown(s)} {k}"
                        for s, k in sorted(splits[(cat, sub)].items()))
        out.append(f"| {escape_markdown(cat)} | {escape_markdown(sub)} | {n} | {per} |")
    return [*out, ""]


def _features() -> list[str]:
    out = ["## Features", "",
           "Every episode holds these arrays (shapes in the dimensions below; "
           "see the toolkit's docs/format.md).", "",
           "| dimension | meaning |", "| --- | --- |"]
    out += [f"| `{d}` | {meaning} |" for d, meaning in DIMENSIONS.items()]
    out += ["", "| feature | dtype | shape | unit | frame | meaning |",
            "| --- | --- | --- | --- | --- | --- |"]
    for f in EPISODE_FIELDS:
        shape = "(" + ", ".join(str(s) for s in f.shape) + ("," if len(f.shape) == 1 else "") + ")"
        out.append(f"| `{f.name}` | {f.dtype} | {shape} | {f.unit} | {f.frame} | "
                   f"{f.description} |")
    out.append("| `meta` | JSON | - | - | - | ids, category, subtype, split, seed, fps, generator "
               "and version, config, package versions, physics, stats |")
    return [*out, ""]


def _stats(stats: Mapping[str, Moments]) -> list[str]:
    out = ["## Statistics", "",
           "From `stats.json` (LeRobot's layout: min, max, mean, std, count per feature).", "",
           "| feature | unit | over | mean | std | min | max | count |",
           "| --- | --- | --- | --- | --- | --- | --- | ---: |"]
    for name, (unit, over) in STATS_FEATURES.items():
        if name not in stats:
            continue
        d = stats[name].to_dict()
        out.append(f"| `{name}` | {unit} | {over} | {_stat_cell(d['mean'])} | "
                   f"{_stat_cell(d['std'])} | {_stat_cell(d['min'])} | {_stat_cell(d['max'])} "
                   f"| {d['count'][0]} |")
    return [*out, ""]


def _generators(info: DatasetInfo) -> list[str]:
    out = ["## Generators", "",
           "The generator configs the episodes were made with, in full: "
           f"[`{INFO_FILE}`]({INFO_FILE}), key `generator_configs` (config key -> generator, "
           "version, config); each episode's `meta` holds its own, with its seed.", "",
           "| config key | generator | version |", "| --- | --- | --- |"]
    md = escape_markdown
    for key, rec in sorted(info.generator_configs.items()):
        out.append(f"| {code_span(key, in_table=True)} | {md(rec.get('generator', '?'))} | "
                   f"{md(rec.get('generator_version', '?'))} |")
    created = info.created
    out += ["", f"Created with pointzero-toolkit "
            f"{created.get('pz_version', '?')}, Python {created.get('python', '?')} on "
            f"{created.get('platform', '?')}."]
    if info.rejections:
        rej = "; ".join(f"{md(g)}: " + ", ".join(f"{md(r)} {md(n)}"
                                                 for r, n in sorted(rs.items()))
                        for g, rs in sorted(info.rejections.items()))
        out.append(f"Samples rejected by the quality gates: {rej}.")
    return [*out, ""]
