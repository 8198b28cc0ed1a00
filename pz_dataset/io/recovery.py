"""What a dataset's shards tell about themselves, for resuming writers and ``pz repair``.

Every shard lists its episodes in its own attributes (``attrs["pz"]["entries"]``)
and every episode group holds its meta, generator config included. From those
the manifest's lines and the info file's ``generator_configs`` can be rebuilt
when a writer stopped before it refreshed them, or when they were damaged.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from typing import Any

from pz_dataset.errors import DatasetFormatError
from pz_dataset.io.layout import EPISODES_GROUP, SHARDS_DIR, Location, episode_path
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.metadata import check_format_version, config_key
from pz_dataset.untrusted import InvalidName, MalformedJSON, check_id, load_json

log = logging.getLogger(__name__)

SHARD_ATTR = "pz"


def _attributes(loc: Location, *parts: str) -> dict[str, Any]:
    """The ``attributes`` of a zarr v3 node's ``zarr.json`` (read as plain JSON)."""
    where = loc.join(*parts, "zarr.json")
    try:
        node = load_json(loc.read_bytes(*parts, "zarr.json"), where)
    except FileNotFoundError:
        raise DatasetFormatError(f"{where}: missing") from None
    except MalformedJSON as exc:
        raise DatasetFormatError(str(exc)) from None
    except OSError as exc:
        raise DatasetFormatError(f"{where}: unreadable ({exc})") from exc
    attrs = node.get("attributes") if isinstance(node, dict) else None
    return attrs if isinstance(attrs, dict) else {}


def shard_entries(loc: Location, name: str) -> list[ManifestEntry]:
    """The manifest entries a shard lists in its own attributes.

    Raises:
        DatasetFormatError: the shard has no pz attributes, another major version,
            or an entry with a missing or malformed field.
    """
    attrs = _attributes(loc, SHARDS_DIR, name).get(SHARD_ATTR)
    if not isinstance(attrs, dict) or not isinstance(attrs.get("entries"), list):
        raise DatasetFormatError(f"{loc.url}/{SHARDS_DIR}/{name}: shard has no "
                                 f"'{SHARD_ATTR}' attributes; it was not written by pz")
    check_format_version(attrs.get("format_version", "?"), f"{loc.url}/{name}")
    where = f"{loc.url}/{SHARDS_DIR}/{name}"
    return [ManifestEntry.from_dict(e, f"{where}: entry {i}")
            for i, e in enumerate(attrs["entries"])]


def episode_meta(loc: Location, shard: str, episode_id: str) -> dict[str, Any]:
    """The meta of episode ``episode_id`` of shard folder ``shard``, from its group's
    attributes.

    ``episode_id`` must be a valid id (it becomes a path) and the meta's own
    ``episode_id`` must be that id: an episode's id is what exporters name files
    after, so a meta that says another id (a path, say) is refused.

    Raises:
        DatasetFormatError: an invalid id, no meta, or a meta naming another id.
    """
    where = f"{loc.url}/{SHARDS_DIR}/{shard}"
    try:
        check_id(episode_id, where)
    except InvalidName as exc:
        raise DatasetFormatError(str(exc)) from None
    meta = _attributes(loc, SHARDS_DIR, shard, episode_path(episode_id)).get("meta")
    if not isinstance(meta, dict):
        raise DatasetFormatError(f"{where}: episode {episode_id} has no meta")
    found = meta.get("episode_id")
    if found != episode_id:
        shown = repr(found) if len(repr(found)) <= 80 else repr(found)[:77] + "..."
        raise DatasetFormatError(f"{where}: episode {episode_id}: its meta's episode_id is "
                                 f"{shown}, not the id it is listed under")
    return meta


def config_record(meta: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """The ``generator_configs`` key and value of an episode's meta."""
    return config_key(meta["generator"], meta["config"]), {
        "generator": meta["generator"], "generator_version": meta["generator_version"],
        "config": meta["config"]}


def generator_configs(loc: Location, entries: Iterable[ManifestEntry]
                      ) -> dict[str, dict[str, Any]]:
    """Every generator config the listed episodes were made with, from their meta."""
    out: dict[str, dict[str, Any]] = {}
    for e in entries:
        try:
            key, record = config_record(episode_meta(loc, e.shard, e.episode_id))
        except (DatasetFormatError, KeyError) as exc:  # a damaged episode: validate names it
            log.warning("cannot read the config of episode %s: %s", e.episode_id, exc)
            continue
        out.setdefault(key, record)
    return out


def unique_entries(entries: list[ManifestEntry]) -> tuple[list[ManifestEntry], int]:
    """Manifest entries without repeated lines (same id, shard and checksum): the
    first of each is kept. Returns the entries and how many were dropped.

    Raises:
        DatasetFormatError: one id listed with two different shards or checksums.
    """
    seen: dict[str, ManifestEntry] = {}
    out = []
    for e in entries:
        first = seen.get(e.episode_id)
        if first is None:
            seen[e.episode_id] = e
            out.append(e)
        elif (first.shard, first.checksum) != (e.shard, e.checksum):
            raise DatasetFormatError(f"episode {e.episode_id} is listed twice with "
                                     f"different content ({first.shard} and {e.shard}); "
                                     "remove one line of manifest.jsonl by hand")
    return out, len(entries) - len(out)


def orphan_groups(loc: Location, name: str, listed: set[str]) -> list[str]:
    """Episode groups in a shard that its own entries do not list: what an
    interrupted episode left (readers ignore them)."""
    path = loc.join(SHARDS_DIR, name, EPISODES_GROUP)
    if not loc.fs.exists(path):
        return []
    names = [p.rstrip("/").rsplit("/", 1)[-1] for p in loc.fs.ls(path, detail=False)]
    return sorted(n for n in names if n not in listed and n != "zarr.json")


def _removable_orphans(loc: Location, names: Iterable[str]) -> Iterator[tuple[str, str]]:
    """(shard, group) of each unlisted episode group of the given shards that may be
    removed: none of a shard reached through a link, or whose entries cannot be read."""
    for name in names:
        if loc.is_link(SHARDS_DIR, name) or loc.is_link(SHARDS_DIR, name, EPISODES_GROUP):
            log.warning("shard %s: a symbolic link on the way to its episode groups; "
                        "nothing removed from it (links are not followed)", name)
            continue
        try:
            listed = {e.episode_id for e in shard_entries(loc, name)}
        except DatasetFormatError as exc:
            log.warning("%s", exc)
            continue
        for orphan in orphan_groups(loc, name, listed):
            yield name, orphan


def remove_orphan_groups(loc: Location, names: Iterable[str]) -> int:
    """Delete the unlisted episode groups of the given shards; returns how many."""
    removed = 0
    for name, orphan in _removable_orphans(loc, names):
        link = loc.is_link(SHARDS_DIR, name, episode_path(orphan))
        log.warning("removing unlisted episode group %s of shard %s (an interrupted "
                    "write)%s", orphan, name, "; a symbolic link: only the link" if link
                    else "")
        loc.remove(SHARDS_DIR, name, episode_path(orphan))
        removed += 1
    return removed


def count_orphan_groups(loc: Location, names: Iterable[str]) -> int:
    """How many groups :func:`remove_orphan_groups` would delete (nothing is)."""
    return sum(1 for _ in _removable_orphans(loc, names))


def shard_pz_attributes(loc: Location, name: str) -> dict[str, Any]:
    """A shard's ``attrs["pz"]`` ({} when it has none): its entries, and the
    per-episode ``episode_stats`` and ``episode_rejections`` it keeps (episode id ->
    stats.json-shaped object / generator -> reason -> count; absent in shards
    written before they were kept)."""
    attrs = _attributes(loc, SHARDS_DIR, name).get(SHARD_ATTR)
    return attrs if isinstance(attrs, dict) else {}
