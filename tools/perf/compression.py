"""Compression of each episode field: stored bytes and decode time per codec.

Usage: ``python -m tools.perf.compression [--data DIR] [--episodes 16]``

Encodes every field of real episodes with each candidate codec (in memory,
chunked as the schema chunks it), then reports the compression ratio and the
decode time per chunk. The codec the schema uses for the field is marked.
Without ``--data`` it generates test-scene episodes at the default resolution.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numcodecs
import numpy as np

from pz_dataset.io.zarr_store import CODEC_SETTINGS
from pz_dataset.schema import EPISODE_FIELDS
from tools.perf.report import table, write_section

CANDIDATES: dict[str, numcodecs.abc.Codec | None] = {
    "none": None,
    "blosc-lz4-noshuffle": numcodecs.Blosc("lz4", 5, numcodecs.Blosc.NOSHUFFLE),
    "blosc-lz4-shuffle": numcodecs.Blosc("lz4", 5, numcodecs.Blosc.SHUFFLE),
    "blosc-lz4-bitshuffle": numcodecs.Blosc("lz4", 5, numcodecs.Blosc.BITSHUFFLE),
    "blosc-lz4hc9-shuffle": numcodecs.Blosc("lz4hc", 9, numcodecs.Blosc.SHUFFLE),
    "blosc-lz4hc9-bitshuffle": numcodecs.Blosc("lz4hc", 9, numcodecs.Blosc.BITSHUFFLE),
    "blosc-zstd3-shuffle": numcodecs.Blosc("zstd", 3, numcodecs.Blosc.SHUFFLE),
    "blosc-zstd3-bitshuffle": numcodecs.Blosc("zstd", 3, numcodecs.Blosc.BITSHUFFLE),
    "zstd3": numcodecs.Zstd(3),
}


def schema_codec_name(spec) -> str:
    s = CODEC_SETTINGS[spec.codec]
    shuffle = s["shuffle"]  # (byte shuffle is a no-op on 1-byte items)
    if s["cname"] == "lz4":
        return f"blosc-lz4-{shuffle}"
    return f"blosc-{s['cname']}{s['clevel']}-{shuffle}"


def chunks_of(a: np.ndarray, chunk: tuple[int, ...]) -> list[np.ndarray]:
    out = []
    for idx in np.ndindex(*[int(np.ceil(n / c)) for n, c in zip(a.shape, chunk, strict=True)]):
        sl = tuple(slice(i * c, (i + 1) * c) for i, c in zip(idx, chunk, strict=True))
        out.append(np.ascontiguousarray(a[sl]))
    return out


def measure(episodes) -> list[list[str]]:
    rows = []
    for spec in EPISODE_FIELDS:
        chunks = []
        for ep in episodes:
            a = getattr(ep, spec.name)
            if a.size:
                chunks += chunks_of(a, spec.resolve_chunks(ep.dims))
        raw = sum(c.nbytes for c in chunks)
        if raw == 0:
            continue
        mine = schema_codec_name(spec)
        for name, codec in CANDIDATES.items():
            t0 = time.perf_counter()
            if codec is None:
                enc = [c.tobytes() for c in chunks]
                te = time.perf_counter() - t0
                t = time.perf_counter()
                for b in enc:
                    np.frombuffer(b, dtype=spec.np_dtype).copy()
                dt = time.perf_counter() - t
            else:
                if name.startswith("blosc"):
                    codec = numcodecs.Blosc(codec.cname, codec.clevel, codec.shuffle)
                enc = [codec.encode(c) for c in chunks]
                te = time.perf_counter() - t0
                t = time.perf_counter()
                for b in enc:
                    codec.decode(b)
                dt = time.perf_counter() - t
            stored = sum(len(b) for b in enc)
            rows.append([spec.name, name + (" **(schema)**" if name == mine else ""),
                         f"{raw / stored:.2f}", f"{stored / len(episodes) / 1e3:.1f}",
                         f"{te / len(chunks) * 1e3:.3f}", f"{dt / len(chunks) * 1e3:.3f}",
                         f"{raw / dt / 1e9:.2f}"])
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", help="dataset folder (default: generate test-scene episodes)")
    ap.add_argument("--episodes", type=int, default=16)
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    import pz_dataset

    if args.data:
        ds = pz_dataset.open(args.data)
        source = f"`{args.data}`"
    else:
        from generators.runner import generate_dataset
        from generators.test_scene import GENERATOR, TestSceneConfig

        tmp = tempfile.mkdtemp(prefix="pz-compress-")
        generate_dataset(GENERATOR, TestSceneConfig(), tmp, num_episodes=args.episodes,
                         seed=123, progress=True)
        ds = pz_dataset.open(tmp)
        source = "test-scene episodes at the default 224x224 resolution (seed 123)"
    episodes = [ds[i] for i in range(min(args.episodes, len(ds)))]
    mean_n = np.mean([ep.dims["N"] for ep in episodes])
    rows = measure(episodes)
    header = ["field", "codec", "ratio", "kB / episode", "encode ms / chunk",
              "decode ms / chunk", "decode GB/s"]
    body = (f"{len(episodes)} {source}, mean N = {mean_n:.0f} points, T = "
            f"{episodes[0].dims['T']}. Ratio = raw / stored bytes; decode on one core.\n\n"
            + table(header, rows))
    print(body)
    if not args.no_write:
        print("wrote", write_section("compression", "Compression per field", body))


if __name__ == "__main__":
    main()
