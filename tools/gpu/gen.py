"""The ``gen`` part's payload: Warp, Newton, MuJoCo and trimesh for ``pz generate --device cuda``.

Warp's wheel (~150 MB) does not fit one device call (64 MiB with the tree), so the
kit ships it as a *site tarball*: the wheel unpacked as pip would install it, in a
tar compressed with xz (Python's ``lzma`` reads it on any machine; ~100 MB), with
``build --drop-warp-cpu`` also without ``warp/bin/warp-clang.so`` (Warp's CPU kernel
compiler, ~20 MB of it; the GPU compiles with NVRTC, inside ``warp.so``) and its
RECORD line. That tarball is
split into pieces, which with the other wheels are spread over several call
folders (``.gpukit/gen/call1``, ``call2``, ...), each under the size a call can
carry beside the tree. Every call of the part runs ``run.sh gen``: it copies
the pieces its call carried into ``/tmp`` (kept while the machine stays warm,
so the calls must follow each other within ~30 s), and once every piece is there it
joins them, checks each file's sha256 and installs (:func:`stage`).

Only the standard library at import time: :func:`stage` runs on the GPU machine
before anything is installed. See docs/gpu.md.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import lzma
import os
import shutil
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path
from typing import Any

from tools.gpu.layout import sha256

#: the manifest every call folder holds (the same file in each)
MANIFEST = "gen-manifest.json"
FORMAT = 1
#: what a call carries at most [bytes] (the device tool's limit)
CALL_LIMIT = 64 * 2**20
#: kept free in each call beside the tree and the pieces (the tree may grow a little)
CALL_RESERVE = 3 * 2**20
#: distributions shipped as site tarballs (xz packs Warp's 150 MB wheel into ~100 MB)
SITE_TARS = ("warp-lang",)
#: what ``build --drop-warp-cpu`` leaves out: Warp's CPU kernel compiler (~20 MB packed;
#: without it Warp runs on GPUs only, and ``--device cpu`` fails)
DROP_WARP_CPU = {"warp-lang": ("warp/bin/warp-clang.so",)}
#: exit status of ``stage`` while pieces are still to come
INCOMPLETE = 3
#: a Warp kernel cache brought back by an earlier run (``$OUT/warp-cache.tgz``), put into a
#: call folder by hand: no piece of the manifest; ``run.sh gen`` unpacks it into ~/.cache
WARP_CACHE = "warp-cache.tgz"


# --------------------------------------------------------------------- building


def wheel_to_site_tar(wheel: Path, dest: Path, drop: tuple[str, ...] = (), *,
                      preset: int = 6) -> dict[str, Any]:
    """Write ``wheel`` unpacked (as ``pip install --target`` lays out a purelib or
    platlib wheel) into an xz-compressed tar ``dest``, leaving out the paths in ``drop``
    and their RECORD lines. Members are sorted, with zeroed times and owners, so the
    same wheel gives the same tar. Compresses with ``xz -T0`` when that program is
    here (minutes for Warp on two cores), else with :mod:`lzma`. Returns the counts."""
    dropped, kept = [], 0
    tmp = dest.with_name(f".{dest.name}.tmp")
    dest.parent.mkdir(parents=True, exist_ok=True)
    xz = shutil.which("xz")
    with open(tmp, "wb") as raw:
        proc = None
        if xz:
            proc = subprocess.Popen([xz, "-T0", f"-{preset}", "-c"], stdin=subprocess.PIPE,
                                    stdout=raw)
            sink = proc.stdin
        else:
            sink = lzma.open(raw, "wb", preset=preset)
        try:
            with zipfile.ZipFile(wheel) as zf, \
                    tarfile.open(fileobj=sink, mode="w|", format=tarfile.PAX_FORMAT) as tar:
                for info in sorted(zf.infolist(), key=lambda i: i.filename):
                    name = info.filename
                    if info.is_dir():
                        continue
                    if name in drop:
                        dropped.append(name)
                        continue
                    data = zf.read(info)
                    if name.endswith(".dist-info/RECORD"):
                        data = "".join(line for line in data.decode().splitlines(True)
                                       if line.split(",", 1)[0] not in drop).encode()
                    ti = tarfile.TarInfo(name)
                    ti.size = len(data)
                    ti.mtime = 0
                    ti.mode = 0o755 if (info.external_attr >> 16) & 0o111 else 0o644
                    tar.addfile(ti, io.BytesIO(data))
                    kept += 1
        finally:
            sink.close()
            if proc is not None and proc.wait() != 0:
                tmp.unlink(missing_ok=True)
                raise RuntimeError(f"xz failed with exit {proc.returncode}")
    missing = sorted(set(drop) - set(dropped))
    if missing:
        tmp.unlink(missing_ok=True)
        raise ValueError(f"{wheel.name}: {', '.join(missing)} not in the wheel")
    os.replace(tmp, dest)
    return {"files": kept, "dropped": dropped, "compressor": "xz" if xz else "lzma"}


def split_file(path: Path, dest: Path, piece_bytes: int) -> list[dict[str, Any]]:
    """Cut ``path`` into pieces of at most ``piece_bytes`` in folder ``dest``, named
    ``<name>.part00``, ``.part01``, ... (a file that fits is one piece, named the same
    way). Returns each piece's file, bytes and sha256, in order."""
    if piece_bytes <= 0:
        raise ValueError("piece_bytes must be positive")
    dest.mkdir(parents=True, exist_ok=True)
    pieces = []
    with open(path, "rb") as f:
        i = 0
        while True:
            block = f.read(piece_bytes)
            if not block and i:
                break
            name = f"{path.name}.part{i:02d}"
            (dest / name).write_bytes(block)
            pieces.append({"file": name, "bytes": len(block),
                           "sha256": hashlib.sha256(block).hexdigest()})
            i += 1
            if len(block) < piece_bytes:
                break
    return pieces


def plan_calls(sizes: list[int], capacity: int) -> list[int]:
    """The call (1, 2, ...) of each item, first fit in the given order, every call's
    items together at most ``capacity`` bytes.

    Raises:
        ValueError: an item larger than ``capacity``.
    """
    loads: list[int] = []
    calls = []
    for size in sizes:
        if size > capacity:
            raise ValueError(f"an item of {size} bytes does not fit a call of {capacity}")
        for i, load in enumerate(loads):
            if load + size <= capacity:
                loads[i] += size
                calls.append(i + 1)
                break
        else:
            loads.append(size)
            calls.append(len(loads))
    return calls


def pack_calls(files: list[dict[str, Any]], dest: Path, capacity: int,
               work: Path) -> dict[str, Any]:
    """Split ``files`` (each ``{"path", "kind": "site"|"wheel", ...}``) into pieces of at
    most ``capacity`` bytes, spread them over call folders ``dest/call1``, ... and
    write the manifest into each. Each piece counts its bytes plus 4 KiB (the device
    tool's charge per entry). Earlier call folders in ``dest`` are removed (only
    those). Returns the manifest."""
    for old in dest.glob("call*"):
        if old.is_dir():
            shutil.rmtree(old)
    entries, pieces = [], []
    for f in files:
        path = Path(f["path"])
        got = split_file(path, work / "pieces", capacity - 4096)
        entry = {k: v for k, v in f.items() if k != "path"}
        entry.update(file=path.name, bytes=path.stat().st_size, sha256=sha256(path),
                     pieces=got)
        entries.append(entry)
        pieces += got
    order = sorted(range(len(pieces)), key=lambda i: -pieces[i]["bytes"])
    calls = plan_calls([pieces[i]["bytes"] + 4096 for i in order], capacity)
    for i, call in zip(order, calls, strict=True):
        pieces[i]["call"] = call
    n = max(calls, default=0)
    manifest = {"format": FORMAT, "calls": n, "capacity": capacity, "files": entries}
    text = json.dumps(manifest, indent=1) + "\n"
    for call in range(1, n + 1):
        folder = dest / f"call{call}"
        folder.mkdir(parents=True)
        (folder / MANIFEST).write_text(text)
    for p in pieces:
        os.replace(work / "pieces" / p["file"], dest / f"call{p['call']}" / p["file"])
    return manifest


def build_gen(root: Path, *, capacity: int | None = None,
              drop: dict[str, tuple[str, ...]] | None = None) -> dict[str, Any]:
    """Download the ``gen`` part's wheels into ``root/wheels`` (tools.gpu.build), turn
    Warp's into a site tarball (less ``drop``'s files) and pack everything into
    ``root/call*``. ``capacity`` defaults to what a call from this checkout can carry
    beside its tree."""
    drop = drop or {}
    from tools.gpu import recipe
    from tools.gpu.build import build_wheels, runtime_closure
    from tools.gpu.layout import REPO, KitLayout

    pins = {n: v for n, v in sorted(runtime_closure(recipe.GEN_ROOTS).items())
            if n not in recipe.DEVICE_IMAGE}
    wheels = build_wheels(KitLayout(root), pins, folder=root / "wheels")
    if capacity is None:
        from tools.gpu.travel import measure

        tree = measure(REPO, []).total.charged
        capacity = CALL_LIMIT - tree - CALL_RESERVE - 4096 * 8
    files = []
    for w in wheels:
        path = root / "wheels" / w["file"]
        if w["name"] in SITE_TARS:
            left_out = tuple(drop.get(w["name"], ()))
            tar = root / "work" / f"{w['name']}-{w['version']}.site.tar.xz"
            stamp = tar.with_name(tar.name + ".src")
            key = json.dumps([w["sha256"], left_out])
            if not (tar.is_file() and stamp.is_file() and stamp.read_text() == key):
                info = wheel_to_site_tar(path, tar, left_out)
                stamp.write_text(key)
            else:
                info = {"dropped": list(left_out), "reused": True}
            files.append({"path": tar, "kind": "site", "name": w["name"],
                          "version": w["version"], "wheel": w["file"],
                          "dropped": info["dropped"]})
        else:
            files.append({"path": path, "kind": "wheel", "name": w["name"],
                          "version": w["version"]})
    return pack_calls(files, root, capacity, root / "work")


# ---------------------------------------------------------------------- staging


def stage(calls: list[Path], stage_dir: Path, site: Path, wheels_out: Path) -> int:
    """On the GPU machine: copy the pieces that this call carried (``calls``: its call
    folders) into ``stage_dir``, each checked against the manifest; once every piece
    of every file is there, join them, check each file's sha256, unpack the site
    tarballs into ``site`` and leave the wheels in ``wheels_out`` for pip. Returns 0
    when done (or done before), :data:`INCOMPLETE` while pieces are missing, 1 on a
    damaged piece."""
    stage_dir.mkdir(parents=True, exist_ok=True)
    manifest = None
    for folder in calls:
        m = json.loads((folder / MANIFEST).read_text())
        if manifest is not None and m != manifest:
            print(f"stage: {folder} holds another build's manifest", file=sys.stderr)
            return 1
        manifest = m
    if manifest is None:
        print("stage: no call folder carried", file=sys.stderr)
        return 1
    (stage_dir / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    done = stage_dir / ".done"
    key = hashlib.sha256(json.dumps(manifest, sort_keys=True).encode()).hexdigest()
    if done.is_file() and done.read_text() == key and site.is_dir():
        print(f"stage: already installed from this manifest into {site}")
        return 0
    want = {p["file"]: p for f in manifest["files"] for p in f["pieces"]}
    for folder in calls:
        for path in sorted(folder.iterdir()):
            if path.name in (MANIFEST, WARP_CACHE):
                continue
            p = want.get(path.name)
            if p is None or path.stat().st_size != p["bytes"] or sha256(path) != p["sha256"]:
                print(f"stage: {path} is not a piece of this manifest (or damaged)",
                      file=sys.stderr)
                return 1
            shutil.copyfile(path, stage_dir / path.name)
    missing = [p for name, p in sorted(want.items()) if not (stage_dir / name).is_file()]
    have = len(want) - len(missing)
    print(f"stage: {have} of {len(want)} pieces in {stage_dir}")
    if missing:
        calls_left = sorted({p["call"] for p in missing})
        print(f"stage: waiting for call(s) {', '.join(map(str, calls_left))} of "
              f"{manifest['calls']}: make the next call now (the machine keeps /tmp ~30 s)")
        return INCOMPLETE
    shutil.rmtree(site, ignore_errors=True)
    shutil.rmtree(wheels_out, ignore_errors=True)
    site.mkdir(parents=True)
    wheels_out.mkdir(parents=True)
    for f in manifest["files"]:
        joined = (site.parent / f".{f['file']}.joined") if f["kind"] == "site" \
            else wheels_out / f["file"]
        with open(joined, "wb") as out:
            for p in f["pieces"]:
                with open(stage_dir / p["file"], "rb") as src:
                    shutil.copyfileobj(src, out, 1 << 20)
        if sha256(joined) != f["sha256"]:
            print(f"stage: {f['file']}: sha256 of the joined pieces differs", file=sys.stderr)
            return 1
        if f["kind"] == "site":
            with tarfile.open(joined, "r:xz") as tar:
                tar.extractall(site, filter="data")
            joined.unlink()
            print(f"stage: {f['name']} {f['version']} unpacked into {site} "
                  f"(without {', '.join(f.get('dropped', [])) or 'nothing'})")
    for name in want:
        (stage_dir / name).unlink(missing_ok=True)
    done.write_text(key)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="download, repack and split the part's payload")
    b.add_argument("--root", type=Path, default=None, help="default .gpukit/gen")
    b.add_argument("--drop-warp-cpu", action="store_true", help="leave Warp's CPU "
                   "compiler out (~20 MB less; --device cpu then fails there)")
    b.add_argument("--capacity-mib", type=float, help="bytes a call carries (default: "
                   "64 MiB less the tree and a reserve)")
    s = sub.add_parser("stage", help="(run.sh) gather this call's pieces; install when all came")
    s.add_argument("calls", nargs="+", type=Path)
    s.add_argument("--stage", type=Path, required=True)
    s.add_argument("--site", type=Path, required=True)
    s.add_argument("--wheels", type=Path, required=True)
    args = p.parse_args(argv)
    if args.cmd == "stage":
        return stage(args.calls, args.stage, args.site, args.wheels)
    import logging

    from tools.gpu.layout import DEFAULT_ROOT

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    root = args.root or DEFAULT_ROOT / "gen"
    cap = int(args.capacity_mib * 2**20) if args.capacity_mib else None
    m = build_gen(root, capacity=cap, drop=DROP_WARP_CPU if args.drop_warp_cpu else None)
    for call in range(1, m["calls"] + 1):
        got = [p for f in m["files"] for p in f["pieces"] if p["call"] == call]
        print(f"call{call}: {len(got)} pieces, {sum(p['bytes'] for p in got) / 2**20:.1f} MiB")
    print(f"{m['calls']} calls of at most {m['capacity'] / 2**20:.1f} MiB each in {root}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
