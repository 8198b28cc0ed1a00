"""Contact sheets: one episode per family of a generator, first and last frame."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np

from generators.contract import Generator, Rejected, SheetVariants
from generators.episodes import make_episode
from generators.loops import derive_seed
from pz_dataset.files import atomic_path
from pz_dataset.untrusted import path_inside


def contact_sheet(generator: Generator, config: Any, out: str | os.PathLike[str], *,
                  seed: int = 0, columns: int = 4, max_attempts: int = 40) -> Path:
    """Render each variant of a generator into a labeled PNG grid: the pairs of
    ``generator.sheet_variants(config)`` (label, config) when it has one, else each
    family of ``config.families``, else one episode.

    Raises:
        InvalidName: ``out`` is a symbolic link (it is never written through); said
            before any episode is made.
    """
    from PIL import Image, ImageDraw

    path = Path(out)
    path = path_inside(path.parent, path.name)  # never written through a link
    if isinstance(generator, SheetVariants):
        variants = generator.sheet_variants(config)
    else:
        variants = [(fam, dataclasses.replace(config, families=(fam,)) if fam else config)
                    for fam in (list(getattr(config, "families", ()) or [""]))]
    tiles = []
    for fam, cfg in variants:
        for attempt in range(max_attempts):
            try:
                label = (fam or generator.name).replace(" ", "-")
                ep = make_episode(generator, cfg, episode_id=f"sheet-{label}",
                                  seed=derive_seed(seed, len(tiles), attempt,
                                                   generator=generator.name)).episode
                break
            except Rejected:
                continue
        else:
            raise RuntimeError(f"{generator.name}: every attempt for {fam!r} was rejected")
        tile = np.concatenate([ep.rgb[0], ep.rgb[-1]], axis=1)
        im = Image.fromarray(tile)
        ImageDraw.Draw(im).text((4, 2), fam or generator.name, fill=(255, 255, 255))
        tiles.append(np.asarray(im))
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // columns)
    sheet = np.zeros((rows * h, min(columns, len(tiles)) * w, 3), dtype=np.uint8)
    for i, t in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = t
    with atomic_path(path) as tmp:
        Image.fromarray(sheet).save(tmp, format="PNG")
    return path
