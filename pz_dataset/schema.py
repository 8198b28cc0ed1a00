"""Episode schema v1: the one typed definition of every episode field.

The writer, the reader, the validator, the loader and ``docs/format.md`` all derive
from :data:`EPISODE_FIELDS`; the list of fields is written here and nowhere else.
``python -m tools.docs.format`` prints the Markdown table that ``docs/format.md``
embeds (:func:`markdown_table`; a test checks the two agree).

Shapes use symbolic dimensions:

- ``T``  frames, stored at the generator's frame rate (``meta["fps"]``)
- ``H``, ``W``  image height and width in pixels
- ``N``  tracked points: every foreground pixel of frame 0
- ``Na`` conditioning tracks, 1 to 3
- ``G``  actuators (grippers, pushers), 0 or more
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from pz_dataset.errors import FormatError

#: Version of the on-disk episode format. The major number changes when a reader
#: of the previous major version could not read the data correctly; the minor number
#: when data gain something older readers may ignore (1.1: a crc32c checksum per chunk;
#: 1.2: the manifest in episode-id order, info.json's dataset fingerprint instead of a
#: revision counter, each episode's rejections kept in its shard).
FORMAT_VERSION = "1.2"

#: Dimension names and their meaning, in the order the docs list them.
DIMENSIONS: dict[str, str] = {
    "T": "frames, at the generator's frame rate `meta['fps']` (default 10)",
    "H": "image height in pixels",
    "W": "image width in pixels",
    "N": "tracked points: every foreground pixel of frame 0, in a seeded random order",
    "Na": "conditioning tracks, 1 to 3",
    "G": "actuators (grippers, pushers), 0 or more",
}

#: Allowed range of each dimension (inclusive; ``None`` = unbounded).
DIMENSION_RANGES: dict[str, tuple[int, int | None]] = {
    "T": (2, None),
    "H": (1, None),
    "W": (1, None),
    "N": (1, None),
    "Na": (1, 3),
    "G": (0, None),
}

#: Points per chunk along ``N`` for per-point arrays. Points are stored in a random
#: order, so one chunk (or any contiguous range) is a uniform random subset.
POINT_CHUNK = 1024


class Category(StrEnum):
    """Closed set of episode categories."""

    DEFORMABLE = "deformable"
    ARTICULATED = "articulated"
    RIGID = "rigid"


class Split(StrEnum):
    """Closed set of dataset splits."""

    TRAIN = "train"
    VAL = "val"
    TEST = "test"


class Codec(StrEnum):
    """Compression of a stored array (all lossless; see docs/performance.md)."""

    LZ4HC = "lz4hc"  # Blosc LZ4HC level 9, byte shuffle: fastest decode, for what the loader reads
    LZ4HC_BIT = "lz4hc-bit"  # Blosc LZ4HC level 9, bit shuffle: for booleans the loader reads
    ZSTD = "zstd"  # Blosc Zstandard level 3, byte shuffle: smallest, for the rest


@dataclass(frozen=True)
class FieldSpec:
    """One episode array.

    Attributes:
        name: canonical name, identical in code, files and docs.
        dtype: numpy dtype string (little-endian on disk).
        shape: symbolic shape; entries are dimension names or fixed sizes.
        unit: physical unit, or ``-``.
        frame: coordinate frame the values live in, or ``-``.
        description: meaning, one sentence.
        chunks: chunk shape on disk; dimension names mean "the whole dimension",
            integers are fixed sizes (clipped to the array's extent).
        codec: compression on disk.
    """

    name: str
    dtype: str
    shape: tuple[str | int, ...]
    unit: str
    frame: str
    description: str
    chunks: tuple[str | int, ...]
    codec: Codec

    @property
    def np_dtype(self) -> np.dtype:
        return np.dtype(self.dtype)

    def resolve_shape(self, dims: dict[str, int]) -> tuple[int, ...]:
        """Concrete shape for the given dimension sizes."""
        return tuple(dims[d] if isinstance(d, str) else d for d in self.shape)

    def resolve_chunks(self, dims: dict[str, int]) -> tuple[int, ...]:
        """Concrete chunk shape (every entry at least 1)."""
        shape = self.resolve_shape(dims)
        out = []
        for c, extent in zip(self.chunks, shape, strict=True):
            size = dims[c] if isinstance(c, str) else min(c, extent)
            out.append(max(1, size))
        return tuple(out)


_PC = POINT_CHUNK

#: Every array of an episode, in canonical order.
EPISODE_FIELDS: tuple[FieldSpec, ...] = (
    FieldSpec("rgb", "uint8", ("T", "H", "W", 3), "-", "image",
              "rendered color, sRGB, channels R, G, B", (1, "H", "W", 3), Codec.LZ4HC),
    FieldSpec("depth", "float32", ("T", "H", "W"), "m", "camera",
              "metric z-depth along the camera's optical axis; 0 where no surface",
              (1, "H", "W"), Codec.ZSTD),
    FieldSpec("instance", "uint16", ("T", "H", "W"), "-", "image",
              "instance id per pixel: 0 = background or support, k = object k",
              (1, "H", "W"), Codec.ZSTD),
    FieldSpec("K", "float32", (3, 3), "px", "camera",
              "pinhole intrinsics (OpenCV); pixel centers at integer (u, v)",
              (3, 3), Codec.ZSTD),
    FieldSpec("cam_to_world", "float32", ("T", 4, 4), "m", "camera -> world",
              "camera pose per frame, OpenCV axes (x right, y down, z forward)",
              ("T", 4, 4), Codec.ZSTD),
    FieldSpec("track_uv", "float32", ("N", 2), "px", "image",
              "pixel (u, v) of each tracked point in frame 0", (_PC, 2), Codec.ZSTD),
    FieldSpec("tracks", "float32", ("T", "N", 3), "m", "world",
              "position of each tracked surface point at every frame",
              ("T", _PC, 3), Codec.LZ4HC),
    FieldSpec("visible", "bool", ("T", "N"), "-", "-",
              "point unoccluded and inside the image at frame t", ("T", _PC), Codec.LZ4HC_BIT),
    FieldSpec("point_instance", "uint16", ("N",), "-", "-",
              "instance id of each tracked point (>= 1)", (_PC,), Codec.ZSTD),
    FieldSpec("point_part", "uint16", ("N",), "-", "-",
              "rigid part id of each tracked point within its instance (0 for a "
              "single-part object or a deformable)", (_PC,), Codec.ZSTD),
    FieldSpec("cond_tracks", "float32", ("T", "Na", 3), "m", "world",
              "conditioning trajectories given to the model", ("T", "Na", 3), Codec.LZ4HC),
    FieldSpec("cond_idx", "int32", ("Na",), "-", "-",
              "index into N of each conditioning track, or -1 for an actuator path",
              ("Na",), Codec.ZSTD),
    FieldSpec("actuators", "float32", ("T", "G", 8), "m, -", "world",
              "gripper or pusher pose: x, y, z, quaternion w, x, y, z, closure in [0, 1]",
              ("T", "G", 8), Codec.ZSTD),
)

FIELDS: dict[str, FieldSpec] = {f.name: f for f in EPISODE_FIELDS}
FIELD_NAMES: tuple[str, ...] = tuple(FIELDS)

#: Keys every episode's ``meta`` carries, with their meaning.
META_KEYS: dict[str, str] = {
    "episode_id": "unique id within the dataset",
    "category": "one of " + ", ".join(c.value for c in Category),
    "subtype": "category-specific kind (towel, tshirt, shorts, cabinet, ...)",
    "split": "one of " + ", ".join(s.value for s in Split),
    "seed": "the episode seed every random draw derives from",
    "fps": "frame rate of the stored frames [1/s]",
    "generator": "name of the generator that made the episode",
    "generator_version": "version of that generator",
    "config": "the generator's full config, as a JSON object",
    "versions": "versions of pz and of the simulator and rendering packages",
    "physics": "sampled physical parameters (JSON object, may be empty)",
    "stats": "summary numbers of the episode (JSON object, may be empty)",
}

#: Keys an episode's ``meta`` may carry, with their meaning (absent: the default said).
OPTIONAL_META_KEYS: dict[str, str] = {
    "device": "\"cuda\" when the episode was rendered (and, for cloth, simulated) on a GPU; "
              "absent: the CPU",
}


def infer_dims(shapes: dict[str, tuple[int, ...]]) -> dict[str, int]:
    """Read the dimension sizes off a set of array shapes.

    Raises:
        SchemaError: a field is missing, has the wrong rank, or two fields
            disagree on a dimension.
    """
    dims: dict[str, int] = {}
    for spec in EPISODE_FIELDS:
        if spec.name not in shapes:
            raise SchemaError(spec.name, "missing")
        shape = tuple(shapes[spec.name])
        if len(shape) != len(spec.shape):
            raise SchemaError(spec.name, f"shape {shape} has rank {len(shape)}, "
                              f"expected {len(spec.shape)} ({_fmt_shape(spec.shape)})")
        for sym, size in zip(spec.shape, shape, strict=True):
            if isinstance(sym, int):
                if size != sym:
                    raise SchemaError(spec.name, f"shape {shape} does not match "
                                      f"{_fmt_shape(spec.shape)}")
            elif sym in dims and dims[sym] != size:
                raise SchemaError(spec.name, f"shape {shape} gives {sym}={size}, but an "
                                  f"earlier field gives {sym}={dims[sym]}")
            else:
                dims[sym] = size
    for sym, (lo, hi) in DIMENSION_RANGES.items():
        if dims[sym] < lo or (hi is not None and dims[sym] > hi):
            rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
            raise SchemaError("-", f"dimension {sym}={dims[sym]} outside {rng}")
    return dims


class SchemaError(FormatError, ValueError):
    """An array does not match the schema."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}")


def _fmt_shape(shape: tuple[str | int, ...]) -> str:
    inner = ", ".join(str(s) for s in shape)
    return f"({inner},)" if len(shape) == 1 else f"({inner})"


def markdown_table() -> str:
    """The schema as the Markdown tables embedded in docs/format.md."""
    lines = [
        f"Format version: **{FORMAT_VERSION}**",
        "",
        "| dimension | meaning | range |",
        "| --- | --- | --- |",
    ]
    for sym, meaning in DIMENSIONS.items():
        lo, hi = DIMENSION_RANGES[sym]
        lines.append(f"| `{sym}` | {meaning} | {lo}..{hi if hi is not None else ''} |")
    lines += [
        "",
        "| name | dtype | shape | unit | frame | chunks on disk | codec | meaning |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for f in EPISODE_FIELDS:
        lines.append(
            f"| `{f.name}` | {f.dtype} | {_fmt_shape(f.shape)} | {f.unit} | {f.frame} | "
            f"{_fmt_shape(f.chunks)} | {f.codec.value} | {f.description} |"
        )
    lines += ["", "| meta key | meaning |", "| --- | --- |"]
    for key, meaning in META_KEYS.items():
        lines.append(f"| `{key}` | {meaning} |")
    for key, meaning in OPTIONAL_META_KEYS.items():
        lines.append(f"| `{key}` (optional) | {meaning} |")
    return "\n".join(lines) + "\n"
