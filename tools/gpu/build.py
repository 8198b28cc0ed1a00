"""Building the GPU kit: wheels, the short run's data as one .tgz, a manifest.

Every stage is resumable and skipped when its output is already there and
matches the manifest (same pinned wheels, same data recipe, same checksums).
Generation resumes episode by episode (``pz generate`` skips episodes already
written), so an interrupted build loses at most the episodes in flight.
"""

from __future__ import annotations

import gzip
import importlib.metadata as md
import json
import logging
import os
import shutil
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name, parse_wheel_filename

from pz_dataset.files import write_text_atomic
from tools.gpu import recipe
from tools.gpu.layout import KitLayout, sha256

log = logging.getLogger(__name__)

MANIFEST_FORMAT = 1


# ------------------------------------------------------------------------ wheels


def runtime_closure(roots: tuple[str, ...] = recipe.RUNTIME_ROOTS) -> dict[str, str]:
    """Installed distributions needed by ``roots`` (requirements without extras,
    markers evaluated here), name -> installed version.

    Raises:
        RuntimeError: a needed distribution is not installed here.
    """
    found: dict[str, str] = {}
    stack = [canonicalize_name(r) for r in roots]
    while stack:
        name = stack.pop()
        if name in found:
            continue
        try:
            found[name] = md.version(name)
        except md.PackageNotFoundError as exc:
            raise RuntimeError(f"{name} is needed by the GPU parts but not installed here; "
                               "run `make install` first") from exc
        for line in md.requires(name) or []:
            req = Requirement(line)
            if req.marker is None or req.marker.evaluate({"extra": ""}):
                stack.append(canonicalize_name(req.name))
    return found


def wheel_pins() -> dict[str, str]:
    """The distributions the GPU image lacks, pinned to the versions installed here."""
    return {n: v for n, v in sorted(runtime_closure().items()) if n not in recipe.DEVICE_IMAGE}


def _wheel_name(path: Path) -> tuple[str, str]:
    name, version, _, _ = parse_wheel_filename(path.name)
    return canonicalize_name(name), str(version)


def build_wheels(layout: KitLayout, pins: dict[str, str], *, folder: Path | None = None
                 ) -> list[dict[str, Any]]:
    """Download the pinned wheels for CPython 3.12 manylinux x86-64 into the kit
    (``pip download --no-deps --only-binary=:all:``; ``folder``, default the kit's
    wheels), unless they are there already; wheels of other versions or packages are
    removed."""
    folder = layout.wheels if folder is None else folder
    have = {_wheel_name(p): p for p in folder.glob("*.whl")} if folder.is_dir() else {}
    want = set(pins.items())
    if set(have) != want:
        folder.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=folder.parent) as tmp:
            cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps",
                   "--only-binary=:all:", "--python-version", recipe.PYTHON_VERSION,
                   "--implementation", "cp", "--dest", tmp]
            for plat in recipe.PLATFORMS:
                cmd += ["--platform", plat]
            cmd += [f"{n}=={v}" for n, v in sorted(pins.items())]
            log.info("downloading %d wheels: %s", len(pins),
                     ", ".join(f"{n}=={v}" for n, v in sorted(pins.items())))
            subprocess.run(cmd, check=True)
            got = {_wheel_name(p): p for p in Path(tmp).glob("*.whl")}
            if set(got) != want:
                raise RuntimeError(f"pip downloaded {sorted(got)}, expected {sorted(want)}")
            staging = folder.parent / f".{folder.name}.tmp"
            shutil.rmtree(staging, ignore_errors=True)
            staging.mkdir(parents=True)
            for p in got.values():
                shutil.move(p, staging / p.name)
            shutil.rmtree(folder, ignore_errors=True)
            folder.parent.mkdir(parents=True, exist_ok=True)
            os.replace(staging, folder)
    else:
        log.info("wheels up to date: %s", ", ".join(f"{n}=={v}" for n, v in sorted(want)))
    return [{"file": p.name, "name": _wheel_name(p)[0], "version": _wheel_name(p)[1],
             "bytes": p.stat().st_size, "sha256": sha256(p)}
            for p in sorted(folder.glob("*.whl"))]


# -------------------------------------------------------------------------- data


def generate_data(layout: KitLayout, steps: tuple[recipe.GenerateStep, ...]) -> None:
    """Run the recipe's ``pz generate`` commands into the kit's work folder (resumable)."""
    for i, step in enumerate(steps, 1):
        out = layout.raw_data / step.out
        log.info("data %d/%d: pz %s", i, len(steps), " ".join(step.argv(str(out))))
        subprocess.run([sys.executable, "-m", "pz_dataset.cli", *step.argv(str(out))],
                       check=True)


def pack_data(folders: dict[str, Path], dest: Path, *, progress: bool = False
              ) -> dict[str, Any]:
    """Pack dataset folders into one gzip tarball, each under its key (``train/``,
    ``eval/``), in sorted order with zeroed owners and times, so the same files give
    the same bytes. Writer lock files stay out. Returns counts of what went in."""
    from tqdm import tqdm

    from pz_dataset.io.layout import LOCK_FILE
    from pz_dataset.io.reader import open_dataset

    files = dirs = raw = 0
    episodes = {}
    tmp = dest.with_name(f".{dest.name}.tmp")
    dest.parent.mkdir(parents=True, exist_ok=True)
    bar = tqdm(desc=f"packing {dest.name}", unit=" entries", disable=not progress)
    try:
        with open(tmp, "wb") as fobj, \
                gzip.GzipFile(filename="", fileobj=fobj, mode="wb", mtime=0,
                              compresslevel=6) as gz, \
                tarfile.open(fileobj=gz, mode="w", format=tarfile.PAX_FORMAT) as tar:
            for key, folder in sorted(folders.items()):
                folder = Path(folder)
                episodes[key] = len(open_dataset(str(folder)))
                for base, subdirs, names in os.walk(folder):
                    subdirs.sort()
                    rel = Path(key) / Path(base).relative_to(folder)
                    tar.addfile(_tarinfo(Path(base), rel.as_posix()))
                    dirs += 1
                    for name in sorted(names):
                        if name == LOCK_FILE:
                            continue
                        path = Path(base) / name
                        info = _tarinfo(path, (rel / name).as_posix())
                        with open(path, "rb") as f:
                            tar.addfile(info, f)
                        files += 1
                        raw += info.size
                    bar.update(1 + len(names))
        os.replace(tmp, dest)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    finally:
        bar.close()
    return {"episodes": episodes, "files": files, "dirs": dirs, "raw_bytes": raw}


def _tarinfo(path: Path, arcname: str) -> tarfile.TarInfo:
    st = path.lstat()
    info = tarfile.TarInfo(arcname)
    info.mode = st.st_mode & 0o755
    info.mtime = 0
    if path.is_dir():
        info.type = tarfile.DIRTYPE
    elif path.is_file() and not path.is_symlink():
        info.size = st.st_size
    else:
        raise ValueError(f"{path}: only plain files and folders go into the kit's data")
    return info


# ---------------------------------------------------------------------- the kit


def read_manifest(layout: KitLayout) -> dict[str, Any]:
    try:
        return json.loads(layout.manifest.read_text())
    except (OSError, ValueError):
        return {}


def build(layout: KitLayout, *, wheels: bool = True,
          steps: tuple[recipe.GenerateStep, ...] | None = recipe.SHORT_RUN_DATA,
          data_dirs: dict[str, Path] | None = None, note: str | None = None,
          progress: bool = True) -> dict[str, Any]:
    """Build (or bring up to date) the kit in ``layout``; returns the manifest.

    ``steps`` generates the data with the recipe; ``data_dirs`` packs existing
    dataset folders instead (``{"train": ..., "eval": ...}``), described by
    ``note``. ``wheels=False`` leaves the wheels out (a CPU smoke test needs none).
    ``progress`` shows tqdm bars while packing.
    """
    from tools.perf.report import machine

    layout.carry.mkdir(parents=True, exist_ok=True)
    old = read_manifest(layout)
    timings: dict[str, float] = {}
    manifest: dict[str, Any] = {"format": MANIFEST_FORMAT, "host": machine(),
                                "python_tags": {"version": recipe.PYTHON_VERSION,
                                                "platforms": list(recipe.PLATFORMS)}}
    t = time.perf_counter()
    if wheels:
        manifest["wheels"] = build_wheels(layout, wheel_pins())
    else:
        shutil.rmtree(layout.wheels, ignore_errors=True)
        manifest["wheels"] = []
    timings["wheels_s"] = time.perf_counter() - t

    t = time.perf_counter()
    if data_dirs is not None:
        spec = {"packed": {k: str(Path(v).resolve()) for k, v in sorted(data_dirs.items())}}
        note = note or "packed from " + ", ".join(f"{k}: {v}" for k, v in spec["packed"].items())
    else:
        spec = recipe.recipe_dict(steps)
        note = note or recipe.data_note(steps)
    previous = old.get("data", {})
    fresh = (previous.get("spec") == spec and layout.data.is_file()
             and previous.get("sha256") == sha256(layout.data))
    if fresh:
        log.info("data up to date: %s (%s)", layout.data, previous["sha256"][:12])
        data = previous
    else:
        if data_dirs is None:
            generate_data(layout, steps)
            data_dirs = {s.out: layout.raw_data / s.out for s in steps}
        log.info("packing %s", layout.data)
        data = {"file": layout.data.name, "spec": spec,
                **pack_data(data_dirs, layout.data, progress=progress)}
        data["bytes"] = layout.data.stat().st_size
        data["sha256"] = sha256(layout.data)
        data["built"] = time.strftime("%Y-%m-%d %H:%M:%S")
        data["build_s"] = time.perf_counter() - t  # generation and packing, when built
    data["note"] = note
    manifest["data"] = data
    timings["data_s"] = time.perf_counter() - t
    manifest["build_seconds"] = timings  # this run's (a stage up to date takes ~0 s)
    write_text_atomic(layout.note, note + "\n")
    sums = [(w["sha256"], f"wheels/{w['file']}") for w in manifest["wheels"]]
    sums.append((data["sha256"], layout.data.name))
    write_text_atomic(layout.sums, "".join(f"{h}  {name}\n" for h, name in sums))
    write_text_atomic(layout.manifest, json.dumps(manifest, indent=1) + "\n")
    return manifest
