"""The dataset's info file and manifest: reading, writing, version checks."""

from __future__ import annotations

import datetime as _dt
import json
import platform
from collections import Counter
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from pz_dataset.episode import canonical_json
from pz_dataset.io.errors import DatasetFormatError, FormatVersionError
from pz_dataset.io.layout import INFO_FILE, MANIFEST_FILE, Location, dumps_line
from pz_dataset.io.manifest import MANIFEST_COLUMNS, ManifestEntry
from pz_dataset.schema import FORMAT_VERSION
from pz_dataset.version import __version__

__all__ = ["MANIFEST_HEADER_KEY", "DatasetFormatError", "DatasetInfo", "FormatVersionError",
           "check_format_version", "config_key", "creation_facts", "manifest_text", "now_iso",
           "read_info", "read_manifest", "summarize"]

MANIFEST_HEADER_KEY = "pz_manifest"


def check_format_version(found: str, where: str) -> None:
    """Raise :class:`FormatVersionError` unless ``found`` has our major version."""
    try:
        major = int(str(found).split(".")[0])
    except ValueError:
        raise DatasetFormatError(
            f"{where}: format_version {found!r} is not 'MAJOR.MINOR'") from None
    ours = int(FORMAT_VERSION.split(".")[0])
    if major != ours:
        if major > ours:
            hint = (f"upgrade the toolkit (pip install -U pointzero-toolkit) to a release "
                    f"that reads format {major}.x")
        else:
            hint = (f"regenerate the dataset with this release, or read it with the "
                    f"release that wrote it (format {major}.x); no converter from "
                    f"{major}.x to {ours}.x exists")
        raise FormatVersionError(
            f"{where}: dataset has format version {found}, but this pz_dataset reads "
            f"format {ours}.x ({FORMAT_VERSION}); {hint}")


@dataclass
class DatasetInfo:
    """Contents of ``info.json``. Unknown keys are kept but ignored."""

    format_version: str = FORMAT_VERSION
    manifest_revision: int = 0
    num_episodes: int = 0
    num_frames: int = 0
    counts: dict[str, dict[str, int]] = field(default_factory=dict)  # category -> subtype -> n
    generator_configs: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: generator -> quality-gate reason -> rejected samples, summed over runs
    rejections: dict[str, dict[str, int]] = field(default_factory=dict)
    created: dict[str, Any] = field(default_factory=dict)
    updated: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, text: str, where: str) -> DatasetInfo:
        try:
            raw = json.loads(text)
        except json.JSONDecodeError as exc:
            raise DatasetFormatError(f"{where}: not valid JSON ({exc})") from exc
        if not isinstance(raw, dict) or "format_version" not in raw:
            raise DatasetFormatError(f"{where}: missing 'format_version'")
        check_format_version(raw["format_version"], where)
        known = {f.name for f in fields(cls)}
        info = cls(**{k: v for k, v in raw.items() if k in known})
        info.extra.update({k: v for k, v in raw.items() if k not in known})
        return info

    def to_json(self) -> str:
        d = asdict(self)
        extra = d.pop("extra")
        return json.dumps({**extra, **d}, indent=2, sort_keys=False) + "\n"


def creation_facts() -> dict[str, Any]:
    """Who and what made a dataset: time, toolkit and Python versions, host OS."""
    return {
        "time": now_iso(),
        "pz_version": __version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def now_iso() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def summarize(entries: list[ManifestEntry]) -> tuple[dict[str, dict[str, int]], int]:
    """Counts per category and subtype, and the total number of frames."""
    by: Counter[tuple[str, str]] = Counter((e.category, e.subtype) for e in entries)
    counts: dict[str, dict[str, int]] = {}
    for (cat, sub), n in sorted(by.items()):
        counts.setdefault(cat, {})[sub] = n
    return counts, sum(e.T for e in entries)


def config_key(generator: str, config: dict[str, Any]) -> str:
    """Stable key of a generator config in ``info.json``."""
    import hashlib

    digest = hashlib.sha256(canonical_json(config).encode()).hexdigest()[:12]
    return f"{generator}:{digest}"


def read_info(loc: Location) -> DatasetInfo:
    if not loc.exists(INFO_FILE):
        raise DatasetFormatError(f"{loc.url}: no {INFO_FILE}; not a pz dataset folder")
    return DatasetInfo.from_json(loc.read_text(INFO_FILE), f"{loc.url}/{INFO_FILE}")


def read_manifest(loc: Location) -> tuple[dict[str, Any], list[ManifestEntry]]:
    """Header and entries of the manifest ([] entries if there is none yet).

    Raises:
        DatasetFormatError: a line that is not JSON, no header, or an entry with a
            missing or malformed field (the line and the field are named).
    """
    where = f"{loc.url}/{MANIFEST_FILE}"
    if not loc.exists(MANIFEST_FILE):
        return {MANIFEST_HEADER_KEY: 1, "revision": 0, "format_version": FORMAT_VERSION}, []
    lines = [ln for ln in loc.read_text(MANIFEST_FILE).splitlines() if ln.strip()]
    if not lines:
        raise DatasetFormatError(f"{where}: empty (expected a header line)")
    try:
        header = json.loads(lines[0])
        rows = [json.loads(ln) for ln in lines[1:]]
    except json.JSONDecodeError as exc:
        raise DatasetFormatError(f"{where}: line is not valid JSON ({exc})") from exc
    if not isinstance(header, dict) or MANIFEST_HEADER_KEY not in header:
        raise DatasetFormatError(f"{where}: first line is not a manifest header")
    check_format_version(header.get("format_version", "?"), where)
    entries = [ManifestEntry.from_dict(row, f"{where}: line {i + 2}")
               for i, row in enumerate(rows)]
    return header, entries


def manifest_text(revision: int, entries: list[ManifestEntry]) -> str:
    """The whole ``manifest.jsonl``: the header line, then one line per entry."""
    header = {MANIFEST_HEADER_KEY: 1, "revision": revision, "format_version": FORMAT_VERSION,
              "columns": list(MANIFEST_COLUMNS)}
    rows = [dumps_line(header)] + [dumps_line(e.to_dict()) for e in entries]
    return "\n".join(rows) + "\n"
