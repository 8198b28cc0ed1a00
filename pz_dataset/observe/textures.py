"""Albedo textures: procedural families made on the fly, or images from a user's folder.

Every procedural texture tiles (integer frequencies and wrap-around noise
grids), so a support whose uv repeats shows no seams. Colors are sRGB-encoded
albedo in [0, 1], as image textures are; the shader linearizes them.
"""

from __future__ import annotations

import colorsys
import functools
import logging
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

#: Every procedural family, in the order ``procedural_texture`` knows them.
PATTERNS = ("solid", "checker", "stripes", "dots", "noise", "wood", "fabric", "marble")
#: File endings read from ``texture_dir`` (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def hsv(h: float, s: float, v: float) -> np.ndarray:
    """One sRGB color from hue (wrapping), saturation and value in [0, 1], shape (3,)."""
    return np.array(colorsys.hsv_to_rgb(h % 1.0, float(np.clip(s, 0, 1)),
                                        float(np.clip(v, 0, 1))))


def random_palette(rng: np.random.Generator) -> np.ndarray:
    """Two contrasting albedos in [0, 1], shape (2, 3)."""
    a = rng.uniform(0.05, 0.95, 3)
    b = np.clip(1.0 - a + rng.normal(0, 0.15, 3), 0.05, 0.95)
    return np.stack([a, b])


def value_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Tileable smooth value noise in [0, 1], shape (size, size): a random
    ``cells`` x ``cells`` grid (wrapping), smoothstep-interpolated."""
    grid = rng.random((cells, cells))
    g = np.arange(size) * cells / size
    i = np.floor(g).astype(np.int64)
    f = g - i
    f = f * f * (3 - 2 * f)
    i0, i1 = i % cells, (i + 1) % cells
    fx, fy = f[None, :], f[:, None]
    # along x once per grid row, then the rows gathered: the same values as
    # interpolating grid[i0][:, i0] ... at every pixel
    rows = grid[:, i0] * (1 - fx) + grid[:, i1] * fx
    return rows[i0] * (1 - fy) + rows[i1] * fy


def fbm(rng: np.random.Generator, size: int, cells: int, octaves: int = 4,
        gain: float = 0.5) -> np.ndarray:
    """Fractal sum of tileable value noise, normalized to [0, 1], shape (size, size)."""
    out = np.zeros((size, size))
    amp, total = 1.0, 0.0
    for o in range(octaves):
        c = cells * 2 ** o
        if c > size:
            break
        out += amp * value_noise(rng, size, c)
        total += amp
        amp *= gain
    return out / total


@functools.lru_cache(maxsize=8)
def _unit_grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    """``y, x`` of ``np.mgrid[0:size, 0:size] / size`` (read-only, made once a size)."""
    y, x = np.mgrid[0:size, 0:size] / size
    y.setflags(write=False)
    x.setflags(write=False)
    return y, x


def _mix(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> list[np.ndarray]:
    """Per channel ``a (1 - mask) + b mask`` of colors ``a``, ``b`` (3,): the planes of
    ``a * (1 - mask[..., None]) + b * mask[..., None]``, value for value, without
    broadcasting a trailing axis of 3 (numpy's slow case)."""
    keep = 1 - mask
    return [a[c] * keep + b[c] * mask for c in range(3)]


def procedural_texture(rng: np.random.Generator, size: int = 128,
                       patterns: tuple[str, ...] = PATTERNS) -> np.ndarray:
    """A random tileable texture in [0, 1] (sRGB albedo), shape (size, size, 3).

    Families (``patterns`` picks among them uniformly): ``solid`` (plain color
    with subtle noise), ``checker``, ``stripes``, ``dots``, ``noise`` (fractal
    value noise), ``wood`` (warped grain bands), ``fabric`` (plain weave),
    ``marble`` (veins in stone). Scale (integer frequencies) and hue are random.

    Computed one color channel at a time: the same values as broadcasting over the
    whole (size, size, 3) image, about 1.3 times faster at 128 x 128.
    """
    unknown = sorted(set(patterns) - set(PATTERNS))
    if unknown or not patterns:
        raise ValueError(f"unknown texture patterns {unknown}; choose from {list(PATTERNS)}")
    kind = str(rng.choice(list(patterns)))
    y, x = _unit_grid(size)
    if kind in ("checker", "stripes", "dots", "noise"):
        c = random_palette(rng)
        if kind == "checker":
            n = int(rng.integers(2, 9))
            mask = ((np.floor(x * n) + np.floor(y * n)) % 2).astype(float)
        elif kind == "stripes":
            kx, ky = (int(k) for k in rng.integers(0, 8, 2))
            kx = max(kx, 1) if ky == 0 else kx
            mask = (np.floor(2 * (x * kx + y * ky)) % 2).astype(float)
        elif kind == "dots":
            n = int(rng.integers(3, 8))
            fx, fy = (x * n) % 1 - 0.5, (y * n) % 1 - 0.5
            mask = (fx * fx + fy * fy < rng.uniform(0.04, 0.16)).astype(float)
        else:
            mask = fbm(rng, size, int(rng.integers(2, 9)), octaves=int(rng.integers(1, 5)))
        planes = _mix(c[0], c[1], mask)
    elif kind == "solid":
        base = hsv(rng.random(), rng.uniform(0.0, 0.8), rng.uniform(0.15, 0.95))
        shade = 1 + rng.uniform(0.02, 0.1) * (fbm(rng, size, int(rng.integers(2, 6))) - 0.5)
        planes = [base[c] * shade for c in range(3)]
    elif kind == "wood":
        hue = rng.uniform(0.04, 0.11)
        light = hsv(hue, rng.uniform(0.35, 0.7), rng.uniform(0.55, 0.9))
        dark = light * rng.uniform(0.45, 0.75)
        bands = int(rng.integers(3, 14))
        warp = fbm(rng, size, int(rng.integers(2, 5)), octaves=3)
        along = x if rng.random() < 0.5 else y  # grain direction
        across = y if along is x else x
        phase = bands * across + rng.uniform(1.0, 3.0) * warp + 0.3 * np.sin(2 * np.pi * along)
        ring = 0.5 + 0.5 * np.cos(2 * np.pi * phase)
        ring = ring ** rng.uniform(1.5, 4.0)
        fibre = fbm(rng, size, max(size // 4, 2), octaves=1)
        mask = np.clip(ring + 0.15 * (fibre - 0.5), 0, 1)
        planes = _mix(light, dark, mask)
    elif kind == "fabric":
        n = int(rng.integers(8, 33))  # threads per tile
        hue = rng.random()
        warp_c = hsv(hue, rng.uniform(0.1, 0.8), rng.uniform(0.25, 0.9))
        weft_c = hsv(hue + rng.normal(0, 0.08), rng.uniform(0.1, 0.8), rng.uniform(0.25, 0.9))
        gx, gy = x * n, y * n
        over = ((np.floor(gx) + np.floor(gy)) % 2) == 0  # plain weave: alternate over/under
        prof_x = np.sin(np.pi * (gx % 1.0)) ** 0.6  # thread cross-section brightness
        prof_y = np.sin(np.pi * (gy % 1.0)) ** 0.6
        prof = np.where(over, prof_x, prof_y)
        fuzz = fbm(rng, size, max(size // 4, 2), octaves=1)
        shade = 0.65 + 0.35 * prof + 0.1 * (fuzz - 0.5)
        planes = [np.where(over, warp_c[c], weft_c[c]) * shade for c in range(3)]
    else:  # marble
        base = hsv(rng.random(), rng.uniform(0.0, 0.25), rng.uniform(0.6, 0.95))
        vein = hsv(rng.random(), rng.uniform(0.0, 0.4), rng.uniform(0.1, 0.5))
        kx, ky = int(rng.integers(1, 4)), int(rng.integers(0, 4))
        turb = fbm(rng, size, int(rng.integers(2, 5)), octaves=5)
        s = np.abs(np.sin(2 * np.pi * (kx * x + ky * y + rng.uniform(1.5, 4.0) * turb)))
        mask = (1 - s) ** rng.uniform(4.0, 12.0)
        cloud = fbm(rng, size, int(rng.integers(2, 6)), octaves=3)
        stone, keep = 0.9 + 0.1 * cloud, 1 - mask
        planes = [(base[c] * stone) * keep + vein[c] * mask for c in range(3)]
    grain = rng.uniform(0.0, 0.04)
    factor = 1 + grain * rng.standard_normal((size, size))
    return np.stack([np.clip(p * factor, 0.0, 1.0) for p in planes], axis=-1)


def image_paths(texture_dir: str | Path) -> list[Path]:
    """Image files directly in ``texture_dir`` (by ending), sorted by name.

    Raises:
        FileNotFoundError: the folder does not exist or holds no image file.
    """
    root = Path(texture_dir).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"observer.appearance.texture_dir: {root} is not a folder")
    paths = sorted(p for p in root.iterdir()
                   if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise FileNotFoundError(f"observer.appearance.texture_dir: {root} holds no image "
                                f"({', '.join(IMAGE_SUFFIXES)})")
    return paths


@functools.lru_cache(maxsize=256)
def _load_image(path: str, mtime_ns: int, size: int) -> np.ndarray | None:
    """One image as sRGB floats in [0, 1], resized to (size, size, 3); None if unreadable."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            im = im.convert("RGB").resize((size, size), Image.Resampling.BILINEAR)
            arr = np.asarray(im, dtype=np.float64) / 255.0
    except (OSError, UnidentifiedImageError, ValueError) as exc:
        log.warning("texture_dir: skipping unreadable image %s (%s)", path, exc)
        return None
    arr.setflags(write=False)
    return arr


def folder_textures(texture_dir: str | Path, size: int = 256) -> list[np.ndarray]:
    """Every readable image of ``texture_dir``, each (size, size, 3) in [0, 1].

    Images are read once per process (cached by path and modification time).

    Raises:
        FileNotFoundError: naming the folder, when it holds no readable image.
    """
    out = []
    for p in image_paths(texture_dir):
        img = _load_image(str(p), p.stat().st_mtime_ns, size)
        if img is not None:
            out.append(img)
    if not out:
        raise FileNotFoundError(f"observer.appearance.texture_dir: no readable image in "
                                f"{Path(texture_dir).expanduser()}")
    return out
