"""Load training batches from a dataset folder and print what they hold.

Usage: python examples/load_batches.py DATASET [--batches 5] [--workers 2]
"""

from __future__ import annotations

import argparse
import time

from pz_dataset.loader import AugmentConfig
from pz_dataset.torch import CategoryMixSampler, PointTrackDataset, denormalize, make_loader


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("dataset")
    ap.add_argument("--batches", type=int, default=5)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)

    ds = PointTrackDataset(args.dataset, num_points=2048, num_frames=10, image_size=224,
                           augment=AugmentConfig(), split="train")
    sampler = CategoryMixSampler(ds, num_samples=args.batches * args.batch_size, seed=0)
    loader = make_loader(ds, args.batch_size, sampler=sampler, num_workers=args.workers)
    t = time.perf_counter()
    for i, batch in enumerate(loader):
        if i == 0:
            for k, v in batch.items():
                print(f"  {k:12s} {tuple(v.shape)!s:22s} {v.dtype}")
    dt = time.perf_counter() - t
    world = denormalize(batch["tracks"], batch)  # back to meters, world frame
    motion = (world[:, -1] - world[:, 0]).norm(dim=-1).mean().item()
    n = args.batches * args.batch_size
    print(f"{n} samples from {len(ds)} training episodes in {dt:.2f} s; mean final "
          f"displacement in the last batch {motion * 100:.1f} cm")
    return {"samples": n, "motion_m": motion}


if __name__ == "__main__":
    main()
