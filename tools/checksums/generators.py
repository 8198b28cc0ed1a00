"""Checksums of episodes made by every generator for fixed seeds (tests only).

``tests/data/generator_checksums.json`` holds what the generators made when it was
recorded; ``tests/generators/test_generator_checksums.py`` makes the same episodes again and
compares. A refactor of the generators must leave every checksum as it is; a change
that is meant to alter episodes re-records the file and says so in its commit:

    OPENBLAS_CORETYPE=Haswell OMP_NUM_THREADS=1 \
        .venv/bin/python -m tools.checksums.generators --record [--only CASE]

(``OPENBLAS_CORETYPE``: the kernels ``tests/conftest.py`` pins, so that a record made on
one CPU type holds on another; ``--record`` refuses to run without it on x86-64.)

A checksum covers every array of the episode (name, dtype, shape, bytes) and the
meta as canonical JSON (with a digest per top-level meta key besides, which names the
key a failure is in), except the values of ``meta["versions"]`` (only its package
names count, so that a version bump of pz or of a simulator package alone does not
re-record the file) and the PartNet fixture's temporary folder (recorded as
``<partnet_root>``). The meta holds no wall-clock, timing or host fields. A seed
whose scene a gate rejects is recorded as ``rejected:<reason>``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pz_dataset.config import from_dict
from pz_dataset.episode import Episode, canonical_json
from tools.checksums import emit

DATA_FILE = Path(__file__).resolve().parents[2] / "tests" / "data" / "generator_checksums.json"

#: a tiny observer: small images, a low point floor
_OBSERVER = {"camera": {"height": 48, "width": 64}, "gates": {"min_points": 30}}


def episode_digest(ep: Episode, folders: dict[str, str] | None = None) -> dict[str, Any]:
    """``sha256`` of the whole episode and a short digest per array and of the meta;
    ``folders`` maps temporary folder names in the meta (a fixture's path in the config)
    to the placeholders they are recorded as."""
    whole = hashlib.sha256()
    parts: dict[str, str] = {}
    for name in sorted(ep.arrays()):
        a = np.ascontiguousarray(ep.arrays()[name])
        head = f"{name}|{a.dtype.str}|{a.shape}|".encode()
        whole.update(head)
        whole.update(a.tobytes())
        parts[name] = hashlib.sha256(head + a.tobytes()).hexdigest()[:16]
    meta = dict(ep.meta)
    meta["versions"] = sorted(meta.get("versions", {}))
    def placed(obj: Any) -> bytes:
        text = canonical_json(obj)
        for folder, placeholder in (folders or {}).items():
            text = text.replace(json.dumps(folder)[1:-1], placeholder)
        return text.encode()

    text = placed(meta)
    whole.update(text)
    parts["meta"] = hashlib.sha256(text).hexdigest()[:16]
    # one digest per top-level meta key as well, so that a failure names the key that
    # changed (config, physics, stats, ...); they are not part of ``sha256``
    for key in sorted(meta):
        parts[f"meta.{key}"] = hashlib.sha256(placed(meta[key])).hexdigest()[:16]
    return {"sha256": whole.hexdigest(), "parts": parts}


@dataclass(frozen=True)
class Case:
    """Episodes of one generator and config for a few seeds."""

    name: str
    generator: str
    config: dict[str, Any]
    seeds: tuple[int, ...]
    #: simulate the seeds together (the generator's batch path) rather than one by one
    batch: bool = False
    #: needs the PartNet fixture folder (its path goes into ``partnet_root``)
    partnet: bool = False


def _cloth(kind: str) -> dict[str, Any]:
    return {"num_frames": 4, "settle_s": 0.25, "prefold_probability": 0.0,
            "subtypes": [kind], "garment": {"target_vertices": 120}, "observer": _OBSERVER}


CASES: tuple[Case, ...] = (
    Case("test-scene", "test-scene", {"num_frames": 5, "observer": _OBSERVER}, (0, 1, 2)),
    Case("rigid", "rigid", {"num_frames": 5, "observer": _OBSERVER}, (0, 1, 2)),
    Case("rigid-tabletop", "rigid", {"preset": "tabletop", "num_frames": 5,
                                     "observer": _OBSERVER}, (0, 1, 2)),
    Case("articulated", "articulated",
         {"num_frames": 5, "observer": _OBSERVER, "min_moving_points": 15,
          "min_moving_flow_px": 1.0}, (0, 1, 2, 3, 4, 5)),
    Case("articulated-partnet", "articulated",
         {"num_frames": 5, "observer": {"camera": {"height": 64, "width": 64},
                                        "gates": {"min_points": 40}},
          "min_moving_points": 10, "min_moving_flow_px": 1.0}, (7, 8, 9), partnet=True),
    Case("cloth-towel", "cloth", _cloth("towel"), (0, 1)),
    Case("cloth-tshirt", "cloth", _cloth("tshirt"), (0,)),
    Case("cloth-shorts", "cloth", _cloth("shorts"), (0,)),
    Case("cloth-towel-batch", "cloth", _cloth("towel"), (1, 2), batch=True),
)


def run_case(case: Case, partnet_root: Path | None = None) -> dict[str, Any]:
    """``{seed: digest or "rejected:<reason>"}`` of the case's episodes."""
    from generators.registry import Rejected, get_generator

    gen = get_generator(case.generator)
    data = dict(case.config)
    if case.partnet:
        if partnet_root is None:
            raise ValueError(f"case {case.name} needs the PartNet fixture folder")
        data["partnet_root"] = str(partnet_root)
    config = from_dict(gen.config_cls, data)
    ids = [f"{case.name}-{s}" for s in case.seeds]
    results = _make(gen, config, list(case.seeds), ids, case.batch)
    folders = {str(partnet_root): "<partnet_root>"} if case.partnet else {}
    out: dict[str, Any] = {}
    for seed, res in zip(case.seeds, results, strict=True):
        out[str(seed)] = (f"rejected:{res.reason}" if isinstance(res, Rejected)
                          else episode_digest(res, folders))
    return out


def _make(gen: Any, config: Any, seeds: list[int], ids: list[str],
          batch: bool) -> list[Episode | Exception]:
    from generators.episodes import make_episodes

    if batch:  # together, as `--set worlds=K` makes them
        made = make_episodes(gen, config, seeds, ids)
    else:
        made = [make_episodes(gen, config, [s], [e])[0] for s, e in zip(seeds, ids, strict=True)]
    return [m if isinstance(m, Exception) else m.episode for m in made]


def record_all(only: list[str] | None = None) -> dict[str, Any]:
    """Digests of every case, or of the cases named in ``only``."""
    from tests.factories import write_partnet_fixture

    names = {c.name for c in CASES}
    unknown = sorted(set(only or ()) - names)
    if unknown:
        raise SystemExit(f"unknown case(s) {unknown}; the cases are {sorted(names)}")
    with tempfile.TemporaryDirectory() as tmp:
        root = write_partnet_fixture(Path(tmp))
        return {c.name: run_case(c, partnet_root=root) for c in CASES
                if not only or c.name in only}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--record", action="store_true",
                        help=f"write {DATA_FILE.relative_to(Path.cwd())}")
    parser.add_argument("--only", action="append", metavar="CASE",
                        help="record only this case (repeatable); the others stay as recorded")
    args = parser.parse_args()
    import os
    import platform

    # the same pin as tests/conftest.py's (which must set it before numpy loads)
    if (args.record and platform.machine().lower() in ("x86_64", "amd64")
            and os.environ.get("OPENBLAS_CORETYPE") != "Haswell"):
        raise SystemExit("set OPENBLAS_CORETYPE=Haswell before recording (the kernels the "
                         "tests pin; see tests/conftest.py)")
    table = record_all(args.only)
    if args.only:
        table = {**json.loads(DATA_FILE.read_text()), **table}
    emit(table, DATA_FILE, record=args.record)


if __name__ == "__main__":
    main()
