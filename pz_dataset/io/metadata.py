"""The dataset's info file and manifest: reading, writing, version checks.

Both are untrusted when read (a dataset may come from anywhere): every line is
parsed by :func:`pz_dataset.untrusted.load_json` and every known field is
type-checked, so a malformed value is a :class:`DatasetFormatError` naming the file
and the key, never a traceback. Both are also *reproducible*: the manifest lists
its episodes in episode-id order, and ``info.json`` holds nothing that depends on
when, in how many processes or in how many interrupted runs a dataset was made
(no times, no revision counters; ``generator_configs`` sorted by key), only what
the episodes themselves determine, down to :func:`fingerprint`.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import platform
from collections import Counter
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from pz_dataset.episode import canonical_json
from pz_dataset.errors import DatasetFormatError, FormatVersionError
from pz_dataset.io.layout import INFO_FILE, MANIFEST_FILE, Location, dumps_line
from pz_dataset.io.manifest import MANIFEST_COLUMNS, ManifestEntry
from pz_dataset.schema import FORMAT_VERSION
from pz_dataset.untrusted import MalformedJSON, load_json
from pz_dataset.version import __version__

__all__ = ["MANIFEST_HEADER_KEY", "DatasetFormatError", "DatasetInfo", "FormatVersionError",
           "check_format_version", "config_key", "creation_facts", "fingerprint",
           "manifest_text", "now_iso", "read_info", "read_manifest", "summarize"]

MANIFEST_HEADER_KEY = "pz_manifest"

#: keys older toolkits wrote into info.json that depended on the run's history
_OBSOLETE_INFO_KEYS = ("manifest_revision", "updated")


def fingerprint(entries: Iterable[ManifestEntry]) -> str:
    """The dataset fingerprint: sha256 over ``<episode_id> <checksum>`` lines of the
    entries in episode-id order, ``sha256:<hex>``. Equal for two folders exactly when
    they hold the same episodes (by id and content), however they were written."""
    h = hashlib.sha256()
    for e in sorted(entries, key=lambda e: e.episode_id):
        h.update(f"{e.episode_id} {e.checksum}\n".encode())
    return "sha256:" + h.hexdigest()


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
    """Contents of ``info.json``. Unknown keys are kept but ignored.

    ``fingerprint`` is :func:`fingerprint` of the manifest the file describes (empty
    in a folder with no episode yet, or one written before it was kept): it tells a
    stale info file (a writer stopped between the two updates) from a current one.
    """

    format_version: str = FORMAT_VERSION
    fingerprint: str = ""
    num_episodes: int = 0
    num_frames: int = 0
    counts: dict[str, dict[str, int]] = field(default_factory=dict)  # category -> subtype -> n
    generator_configs: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: generator -> quality-gate reason -> rejected samples before the listed episodes
    rejections: dict[str, dict[str, int]] = field(default_factory=dict)
    created: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, text: str | bytes, where: str) -> DatasetInfo:
        """Parse and type-check ``info.json``'s text.

        Raises:
            DatasetFormatError: not JSON (or hostile JSON: too deep, huge numbers,
                NaN), not an object, no ``format_version``, or a known key of the
                wrong type (the key is named).
            FormatVersionError: another major format version.
        """
        try:
            raw = load_json(text, where)
        except MalformedJSON as exc:
            raise DatasetFormatError(str(exc)) from None
        if not isinstance(raw, dict) or "format_version" not in raw:
            raise DatasetFormatError(f"{where}: missing 'format_version'")
        if not isinstance(raw["format_version"], str):
            raise DatasetFormatError(f"{where}: 'format_version' must be a string like "
                                     f"'1.2', got {_short(raw['format_version'])}")
        check_format_version(raw["format_version"], where)
        for key, ok, want in _INFO_TYPES:
            if key in raw and not ok(raw[key]):
                raise DatasetFormatError(f"{where}: {key!r} must be {want}, got "
                                         f"{_short(raw[key])}")
        known = {f.name for f in fields(cls)} - {"extra"}
        info = cls(**{k: v for k, v in raw.items() if k in known})
        info.extra.update({k: v for k, v in raw.items()
                           if k not in known and k not in _OBSOLETE_INFO_KEYS})
        return info

    def to_json(self) -> str:
        """The file's text: known keys in field order (``generator_configs`` and
        ``rejections`` sorted by key), unknown ones first, as read."""
        d = asdict(self)
        extra = d.pop("extra")
        d["generator_configs"] = dict(sorted(d["generator_configs"].items()))
        d["rejections"] = {g: dict(sorted(r.items())) for g, r in sorted(d["rejections"].items())}
        return json.dumps({**extra, **d}, indent=2, sort_keys=False, allow_nan=False) + "\n"


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def _is_counts(v: Any) -> bool:
    return isinstance(v, dict) and all(
        isinstance(sub, dict) and all(isinstance(k, str) and _is_count(n) for k, n in sub.items())
        for sub in v.values())


def _is_configs(v: Any) -> bool:
    return isinstance(v, dict) and all(
        isinstance(r, dict) and isinstance(r.get("generator"), str)
        and isinstance(r.get("config"), dict) for r in v.values())


#: known info.json keys: (key, check, what it must be)
_INFO_TYPES = (
    ("fingerprint", lambda v: isinstance(v, str), "a string"),
    ("num_episodes", _is_count, "a non-negative integer"),
    ("num_frames", _is_count, "a non-negative integer"),
    ("counts", _is_counts, "an object of category -> subtype -> count"),
    ("generator_configs", _is_configs,
     "an object of key -> {generator, generator_version, config}"),
    ("rejections", _is_counts, "an object of generator -> reason -> count"),
    ("created", lambda v: isinstance(v, dict), "an object"),
)


def _short(value: Any) -> str:
    text = repr(value) if not isinstance(value, int) or abs(value) < 10 ** 30 else "a huge integer"
    return text if len(text) <= 60 else text[:57] + "..."


def creation_facts() -> dict[str, Any]:
    """What made a dataset: toolkit and Python versions, host OS (no time: the same
    command on the same machine gives the same ``info.json``)."""
    return {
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
    return DatasetInfo.from_json(loc.read_bytes(INFO_FILE), f"{loc.url}/{INFO_FILE}")


def read_manifest(loc: Location) -> tuple[dict[str, Any], list[ManifestEntry]]:
    """Header and entries of the manifest ([] entries if there is none yet).

    Raises:
        DatasetFormatError: a line that is not JSON (or hostile JSON), no header, or
            an entry with a missing or malformed field (the line and the field are
            named).
    """
    where = f"{loc.url}/{MANIFEST_FILE}"
    if not loc.exists(MANIFEST_FILE):
        return {MANIFEST_HEADER_KEY: 1, "revision": 0, "format_version": FORMAT_VERSION}, []
    try:
        text = loc.read_bytes(MANIFEST_FILE).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetFormatError(f"{where}: not UTF-8 text ({exc.reason} at byte "
                                 f"{exc.start})") from None
    lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
    if not lines:
        raise DatasetFormatError(f"{where}: empty (expected a header line)")
    try:
        header = load_json(lines[0][1], f"{where}: line {lines[0][0]}")
        rows = [(n, load_json(ln, f"{where}: line {n}")) for n, ln in lines[1:]]
    except MalformedJSON as exc:
        raise DatasetFormatError(str(exc)) from None
    if not isinstance(header, dict) or MANIFEST_HEADER_KEY not in header:
        raise DatasetFormatError(f"{where}: first line is not a manifest header")
    if not isinstance(header.get("format_version", "?"), str):
        raise DatasetFormatError(f"{where}: the header's format_version is not a string")
    check_format_version(header.get("format_version", "?"), where)
    entries = [ManifestEntry.from_dict(row, f"{where}: line {n}") for n, row in rows]
    return header, entries


def manifest_text(revision: int, entries: list[ManifestEntry]) -> str:
    """The whole ``manifest.jsonl``: the header line, then one line per entry, in
    episode-id order whatever the order of ``entries``."""
    header = {MANIFEST_HEADER_KEY: 1, "revision": revision, "format_version": FORMAT_VERSION,
              "columns": list(MANIFEST_COLUMNS)}
    ordered = sorted(entries, key=lambda e: e.episode_id)
    rows = [dumps_line(header)] + [dumps_line(e.to_dict()) for e in ordered]
    return "\n".join(rows) + "\n"
