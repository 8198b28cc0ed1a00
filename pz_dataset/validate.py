"""Validation of episodes and dataset folders: ``pz validate PATH``.

Checks, each reported with the episode and field it concerns:

- schema: every field present with its dtype and a shape consistent with the
  others; meta keys; dimension ranges;
- values: no NaN or inf, depth >= 0, intrinsics and poses well formed, ids in
  range, track pixels inside the image and on foreground;
- geometry: frame-0 tracks equal the unprojection of frame-0 depth at
  ``track_uv`` (within 1 mm), conditioning tracks equal the dense tracks at
  ``cond_idx``, no point is visible outside the image or behind the camera;
- dataset: info against manifest (counts, and a generator config in
  ``info.json`` for every episode), manifest against shards (a missing
  manifest beside shards is an error), checksums; ``stats.json`` well formed
  and agreeing with the manifest, the ``README.md`` card written for the
  manifest's revision (both without reading arrays).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pz_dataset.episode import Episode, check_meta
from pz_dataset.errors import DatasetFormatError, ShardError
from pz_dataset.geometry import in_image, project, rotation_error, unproject
from pz_dataset.io import stats as feature_stats
from pz_dataset.io.card import card_fingerprint, index_problems
from pz_dataset.io.layout import (
    CARD_FILE,
    EPISODES_GROUP,
    MANIFEST_FILE,
    SHARD_SUFFIX,
    SHARDS_DIR,
    STATS_FILE,
    TMP_PREFIX,
    Location,
    episode_path,
)
from pz_dataset.io.manifest import ManifestEntry
from pz_dataset.io.mcap_episodes import (
    MCAP_SUFFIX,
    is_mcap_folder,
    load_all,
    read_record,
    verify_file,
)
from pz_dataset.io.metadata import config_key, fingerprint, read_info, read_manifest, summarize
from pz_dataset.io.reader import Dataset
from pz_dataset.io.recovery import shard_entries
from pz_dataset.schema import EPISODE_FIELDS, FIELD_NAMES, SchemaError, infer_dims

#: Largest allowed distance between frame-0 tracks and unprojected depth [m].
UNPROJECT_TOL_M = 1e-3
_FLOAT_FIELDS = [f.name for f in EPISODE_FIELDS if f.np_dtype.kind == "f"]


@dataclass(frozen=True)
class Problem:
    """One finding. ``severity`` is ``"error"`` or ``"warning"``."""

    episode: str  # episode id, or "-" for dataset-level findings
    field: str  # schema field, "meta", "manifest", "info" or "shard"
    message: str
    severity: str = "error"


@dataclass
class Report:
    """Findings of a validation run."""

    episodes_checked: int = 0
    problems: list[Problem] = field(default_factory=list)

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "error"]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == "warning"]

    @property
    def ok(self) -> bool:
        return not self.errors

    def format(self, max_rows: int = 200) -> str:
        lines = [f"checked {self.episodes_checked} episodes: {len(self.errors)} errors, "
                 f"{len(self.warnings)} warnings"]
        for p in self.problems[:max_rows]:
            lines.append(f"  {p.severity.upper():7s} {p.episode}  [{p.field}]  {p.message}")
        if len(self.problems) > max_rows:
            lines.append(f"  ... and {len(self.problems) - max_rows} more")
        return "\n".join(lines)


def check_episode(ep: Episode, entry: ManifestEntry | None = None) -> list[Problem]:
    """Every per-episode check; ``entry`` (its manifest line) adds the manifest checks."""
    eid = str(ep.meta.get("episode_id", entry.episode_id if entry else "?"))
    problems: list[Problem] = []

    def bad(field_name: str, message: str) -> None:
        problems.append(Problem(eid, field_name, message))

    # -- schema
    for spec in EPISODE_FIELDS:
        a = getattr(ep, spec.name)
        if a.dtype != spec.np_dtype:
            bad(spec.name, f"dtype {a.dtype}, expected {spec.dtype}")
    try:
        dims = infer_dims({n: getattr(ep, n).shape for n in FIELD_NAMES})
    except SchemaError as exc:
        bad(exc.field, str(exc).split(": ", 1)[-1])
        return problems
    try:
        check_meta(ep.meta)
    except SchemaError as exc:
        bad("meta", str(exc).split(": ", 1)[-1])
    if problems:
        return problems

    # -- manifest line against the episode
    if entry is not None:
        for k, v in dims.items():
            if entry.dims[k] != v:
                bad("manifest", f"manifest says {k}={entry.dims[k]}, arrays give {k}={v}")
        for k in ("category", "subtype", "split", "seed"):
            if getattr(entry, k) != ep.meta.get(k):
                bad("manifest", f"manifest says {k}={getattr(entry, k)!r}, meta says "
                    f"{ep.meta.get(k)!r}")
        checksum = ep.checksum()
        if checksum != entry.checksum:
            bad("manifest", f"checksum mismatch: stored {entry.checksum[:19]}..., "
                f"content {checksum[:19]}...")

    # -- finite values
    finite_ok = True
    for name in _FLOAT_FIELDS:
        a = getattr(ep, name)
        n_bad = int(a.size - np.isfinite(a).sum())
        if n_bad:
            bad(name, f"{n_bad} NaN or inf values")
            finite_ok = False
    if not finite_ok:
        return problems

    T, H, W, N = dims["T"], dims["H"], dims["W"], dims["N"]
    # -- ranges
    if (ep.depth < 0).any():
        bad("depth", f"{int((ep.depth < 0).sum())} negative depths")
    K = ep.K.astype(np.float64)
    if not (K[0, 0] > 0 and K[1, 1] > 0 and np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0):
        bad("K", f"not a pinhole intrinsics matrix: {K.tolist()}")
    cams = ep.cam_to_world.astype(np.float64)
    rot_err = rotation_error(cams[:, :3, :3])
    if (rot_err > 1e-4).any() or (np.linalg.det(cams[:, :3, :3]) <= 0).any():
        bad("cam_to_world", f"rotation not orthonormal (max error {rot_err.max():.2e})")
    if not np.allclose(cams[:, 3], [0, 0, 0, 1]):
        bad("cam_to_world", "last row is not [0, 0, 0, 1]")
    uv = ep.track_uv
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < H - 0.5)
    if not inside.all():
        bad("track_uv", f"{int((~inside).sum())} points outside the {W}x{H} image")
        return problems
    col = np.rint(uv[:, 0]).astype(np.int64)
    row = np.rint(uv[:, 1]).astype(np.int64)
    if len(np.unique(row * W + col)) != N:
        bad("track_uv", "two tracked points share a pixel")
    fg = int((ep.instance[0] > 0).sum())
    if fg != N:
        bad("track_uv", f"frame 0 has {fg} foreground pixels but N={N} points are tracked")
    if (ep.point_instance == 0).any():
        bad("point_instance", f"{int((ep.point_instance == 0).sum())} points with id 0")
    elif not np.array_equal(ep.instance[0, row, col], ep.point_instance):
        n = int((ep.instance[0, row, col] != ep.point_instance).sum())
        bad("point_instance", f"{n} points disagree with instance[0] at their pixel")
    if not ep.visible[0].all():
        bad("visible", f"{int((~ep.visible[0]).sum())} points invisible at frame 0, "
            "where every tracked point is a seen pixel")
    ci = ep.cond_idx
    if ((ci < -1) | (ci >= N)).any():
        bad("cond_idx", f"indices {ci.tolist()} outside -1..{N - 1}")
    if dims["G"]:
        q = ep.actuators[..., 3:7].astype(np.float64)
        qn = np.linalg.norm(q, axis=-1)
        if (np.abs(qn - 1) > 1e-3).any():
            bad("actuators", f"quaternion norm off 1 by up to {np.abs(qn - 1).max():.2e}")
        c = ep.actuators[..., 7]
        if ((c < 0) | (c > 1)).any():
            bad("actuators", "closure outside [0, 1]")

    # -- geometry
    p0 = unproject(uv, ep.depth[0, row, col], K, cams[0])
    err = np.linalg.norm(p0 - ep.tracks[0].astype(np.float64), axis=-1)
    if err.max() > UNPROJECT_TOL_M:
        bad("tracks", f"frame-0 tracks differ from unprojected depth by up to "
            f"{err.max() * 1000:.2f} mm (> {UNPROJECT_TOL_M * 1000:.0f} mm) at "
            f"{int((err > UNPROJECT_TOL_M).sum())} points")
    valid = (ci >= 0) & (ci < N)
    if valid.any():
        diff = np.abs(ep.cond_tracks[:, valid] - ep.tracks[:, ci[valid]]).max()
        if diff > 1e-6:
            bad("cond_tracks", f"differ from tracks at cond_idx by up to {diff:.3g} m")
    outside = 0
    for t in range(T):
        puv, z = project(ep.tracks[t], K, cams[t])
        outside += int((ep.visible[t] & ~in_image(puv, z, H, W)).sum())
    if outside:
        bad("visible", f"{outside} point-frames marked visible outside the image or "
            "behind the camera")
    return problems


def validate_dataset(path_or_url: str, *, check_arrays: bool = True,
                     progress: Callable[[Iterable[Any]], Iterable[Any]] | None = None) -> Report:
    """Validate a dataset folder; never raises for bad content, reports it."""
    report = Report()
    loc = Location(path_or_url)

    def bad(where: str, field_name: str, message: str, severity: str = "error") -> None:
        report.problems.append(Problem(where, field_name, message, severity))

    if is_mcap_folder(loc):
        _validate_mcap(loc, check_arrays, progress, bad, report)
        return report
    try:
        info = read_info(loc)
    except Exception as exc:  # version errors and format errors alike
        bad("-", "info", str(exc))
        return report
    try:  # an entry with an id that could be a path, an integer beyond 64 bits, ...
        header, entries = read_manifest(loc)
    except Exception as exc:  # noqa: BLE001 - whatever the line holds, a listed problem
        bad("-", "manifest", str(exc))
        return report

    on_disk = set(loc.listdir(SHARDS_DIR))
    if not loc.exists(MANIFEST_FILE) and info.num_episodes > 0:
        # info.json describes a manifest that existed; an empty one is a writer that
        # stopped before its first manifest (its shards are adopted on resume)
        shards = sorted(n for n in on_disk if n.endswith(SHARD_SUFFIX)
                        and not n.startswith(TMP_PREFIX))
        if shards:
            bad("-", "manifest", f"no {MANIFEST_FILE}, but {len(shards)} shards are on disk "
                f"(e.g. {shards[0]}): the dataset reads as empty; `pz repair` rebuilds the "
                "manifest from the shards' own entries")

    # -- info against manifest
    counts, frames = summarize(entries)
    found_print = fingerprint(entries)
    stale = info.fingerprint != found_print and bool(entries or info.fingerprint)
    if not stale:
        if info.counts != counts or info.num_episodes != len(entries) or info.num_frames != frames:
            bad("-", "info", f"counts {info.counts} / {info.num_episodes} episodes / "
                f"{info.num_frames} frames disagree with the manifest's {counts} / "
                f"{len(entries)} / {frames}")
    elif not info.fingerprint:
        bad("-", "info", "info.json has no dataset fingerprint (written by an older toolkit, "
            "or a writer stopped before its first manifest); reopen the writer or run "
            "`pz repair` to add it", "warning")
    else:
        bad("-", "info", f"info.json's fingerprint {info.fingerprint[:19]}... is not the "
            f"manifest's {found_print[:19]}... (a writer stopped between the two updates, "
            "or either file was edited); reopen the writer or run `pz repair` to refresh it",
            "warning")
    ids = [e.episode_id for e in entries]
    if ids != sorted(ids):
        bad("-", "manifest", "episodes are not listed in episode-id order (an older toolkit "
            "listed them as they were committed, which differs between runs); reopen the "
            "writer or run `pz repair` to sort them", "warning")
    _check_stats_and_card(loc, found_print, entries, bad)
    dup = [k for k, n in Counter(e.episode_id for e in entries).items() if n > 1]
    if dup:
        bad("-", "manifest", f"duplicate episode ids: {dup[:5]}")

    # -- shards on disk against the manifest
    listed = {e.shard for e in entries}
    for name in sorted(listed - on_disk):
        bad("-", "shard", f"shard {name} is in the manifest but not on disk")
    for name in sorted(on_disk - listed):
        if name.startswith(TMP_PREFIX):
            bad("-", "shard", f"{name} is an unfinished shard of an interrupted writer "
                "(never read; reopening the writer removes it)", "warning")
        else:
            bad("-", "shard", f"shard {name} is not in the manifest (reopening the writer "
                "or `pz repair` adopts it)", "warning")

    ds = Dataset(loc, info, entries)
    for name in sorted(listed & on_disk):
        _check_shard(loc, name, [e for e in entries if e.shard == name], bad)
    if not check_arrays:
        return report
    items: Iterable[int] = range(len(entries))
    if progress is not None:
        items = progress(items)
    no_config: list[str] = []
    for i in items:
        entry = entries[i]
        if entry.shard not in on_disk:
            continue
        try:
            for field_name, message in _missing_chunks(loc, entry):
                bad(entry.episode_id, field_name, message)
            ep = ds[i]
            report.problems.extend(check_episode(ep, entry))
            meta = ep.meta
            if config_key(meta.get("generator", "?"), meta.get("config", {})) \
                    not in info.generator_configs:
                no_config.append(entry.episode_id)
        except ShardError as exc:
            field_name = next((n for n in FIELD_NAMES if f"'{n}'" in str(exc)), "shard")
            bad(entry.episode_id, field_name, str(exc))
        except (TypeError, ValueError):  # meta problems: check_episode named them
            pass
        report.episodes_checked += 1
    if no_config:
        bad("-", "info", f"info.json lacks the generator config of {len(no_config)} listed "
            f"episodes (e.g. {no_config[0]}): resuming their run would fail with 'made with "
            "a different config'; `pz repair` restores them from the episodes' meta",
            "warning" if stale else "error")
    return report


def _check_stats_and_card(loc: Location, found_print: str, entries: list[ManifestEntry],
                          bad: Callable[..., None]) -> None:
    """stats.json: present, LeRobot-shaped (an error if not), agreeing with the
    manifest (a warning if not: a writer stopped before refreshing it); the card:
    present and written for the manifest's fingerprint (warnings)."""
    fix = "reopen the writer or run `pz repair` to rewrite it"
    if not loc.exists(STATS_FILE):
        if entries:
            bad("-", "stats", f"no {STATS_FILE} (datasets written before it was kept have "
                f"none); {fix}", "warning")
    else:
        try:
            stats = feature_stats.from_json(loc.read_bytes(STATS_FILE), STATS_FILE)
        except DatasetFormatError as exc:
            bad("-", "stats", f"{exc}; `pz repair` rewrites it")
        else:
            found = feature_stats.check_against_entries(stats, entries)
            if found:
                bad("-", "stats", f"{STATS_FILE} disagrees with the manifest: "
                    f"{'; '.join(found[:3])} (a writer stopped before refreshing it); {fix}",
                    "warning")
    try:
        for problem in index_problems(loc, entries):
            bad("-", "card", f"{problem} (the episode index the card's configs block "
                f"names); {fix}", "warning")
    except DatasetFormatError as exc:
        bad("-", "card", f"{exc}; `pz repair` replaces it", "warning")
    if not loc.exists(CARD_FILE):
        bad("-", "card", f"no {CARD_FILE} dataset card; {fix}", "warning")
        return
    try:
        written_for = card_fingerprint(loc.read_text(CARD_FILE))
    except DatasetFormatError as exc:
        bad("-", "card", f"{exc}; `pz repair` replaces it", "warning")
        return
    if written_for is None:
        bad("-", "card", f"{CARD_FILE} is not a pz dataset card of this toolkit (no "
            "pz_fingerprint in its front matter); `pz repair` replaces it", "warning")
    elif written_for != found_print:
        bad("-", "card", f"{CARD_FILE} describes dataset fingerprint {written_for[:19]}..., "
            f"the manifest's is {found_print[:19]}...; {fix}", "warning")


def _validate_mcap(loc: Location, check_arrays: bool, progress, bad, report: Report) -> None:
    """A folder of MCAP episodes: each file's record, duplicates, then the arrays."""
    records = []
    for name in loc.listdir():
        if not name.endswith(MCAP_SUFFIX):
            continue
        if name.startswith(TMP_PREFIX):
            bad("-", "shard", f"{name} is an unfinished MCAP file of an interrupted "
                "conversion (never read)", "warning")
            continue
        try:
            records.append(read_record(loc, name))
        except (ShardError, RuntimeError) as exc:
            bad(name, "shard", str(exc))
    dup = [k for k, n in Counter(e.episode_id for e, _ in records).items() if n > 1]
    if dup:
        bad("-", "manifest", f"episode ids in more than one file: {dup[:5]}")
    if not check_arrays:
        return
    items: Iterable[int] = range(len(records))
    if progress is not None:
        items = progress(items)
    for i in items:
        entry, meta = records[i]
        for message in verify_file(loc, entry):
            bad(entry.episode_id, "shard", f"{entry.shard}: {message}")
        try:
            report.problems.extend(check_episode(load_all(loc, entry, meta), entry))
        except ShardError as exc:
            field_name = next((n for n in FIELD_NAMES if f"'{n}'" in str(exc)), "shard")
            bad(entry.episode_id, field_name, str(exc))
        report.episodes_checked += 1


def _check_shard(loc: Location, name: str, entries: list[ManifestEntry],
                 bad: Callable[..., None]) -> None:
    """The shard's own entry list and episode groups against the manifest (read as
    untrusted JSON; no link followed)."""
    if loc.is_link(SHARDS_DIR, name) or loc.is_link(SHARDS_DIR, name, EPISODES_GROUP):
        bad("-", "shard", f"shard {name}: a symbolic link on the way to its episodes (links "
            "in a dataset are not followed; its episodes cannot be read)")
        return
    try:
        groups = set(loc.listdir(SHARDS_DIR, name, EPISODES_GROUP)) - {"zarr.json"}
    except OSError as exc:
        bad("-", "shard", f"shard {name}: cannot read its attributes ({exc})")
        return
    try:  # each entry checked as a manifest line is (ids, shard names, integers)
        own = {e.episode_id: e for e in shard_entries(loc, name)}
    except Exception as exc:  # noqa: BLE001 - version and format errors alike
        bad("-", "shard", f"shard {name}: cannot read its own entries ({exc})")
        return
    for e in entries:
        eid = e.episode_id
        if eid not in own:
            bad(eid, "shard", f"listed in the manifest but not in shard {name}'s own entries")
        elif own[eid].checksum != e.checksum:
            bad(eid, "shard", f"shard {name}'s entry disagrees with the manifest's checksum")
        if eid not in groups:
            bad(eid, "shard", f"shard {name} has no group for this episode")
        elif loc.is_link(SHARDS_DIR, name, EPISODES_GROUP, eid):
            bad(eid, "shard", f"shard {name}: its episode group is a symbolic link (links in "
                "a dataset are not followed)")
    orphans = sorted(groups - set(own))
    if orphans:
        bad("-", "shard", f"shard {name} holds {len(orphans)} unlisted episode groups "
            f"(e.g. {orphans[0]}); readers ignore them", "warning")


def _missing_chunks(loc: Location, entry: ManifestEntry) -> list[tuple[str, str]]:
    """Arrays of an episode whose chunk files are not all on disk."""
    base = loc.join(SHARDS_DIR, entry.shard, episode_path(entry.episode_id))
    prefix = base.rstrip("/") + "/"
    found: Counter[str] = Counter()
    for path in loc.fs.find(base):
        rel = path[len(prefix):] if path.startswith(prefix) else path
        parts = rel.split("/")
        if len(parts) > 2 and parts[1] == "c":
            found[parts[0]] += 1
    dims = entry.dims
    out = []
    for spec in EPISODE_FIELDS:
        shape, chunks = spec.resolve_shape(dims), spec.resolve_chunks(dims)
        expected = int(np.prod([-(-n // c) for n, c in zip(shape, chunks, strict=True)]))
        if found[spec.name] < expected:
            out.append((spec.name, f"{expected - found[spec.name]} of {expected} chunk files "
                        "missing"))
    return out
