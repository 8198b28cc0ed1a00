"""A leaderboard submission from the private test inputs, with a plain numpy model.

The model is written here, not registered as a ``pointzero.models`` entry: every
observed point moves with the displacement of the conditioning track nearest to it
at frame 0. It reads an inputs folder (``pz bench export-inputs``), never the
ground truth, and writes a predictions file for ``pz bench score``.

Usage: python examples/submit_numpy.py INPUTS --out preds.zarr [--name my-team]
"""

from __future__ import annotations

import argparse

import numpy as np

from benchmarks.inputs import read_inputs
from benchmarks.submission import PredictionsWriter


def nearest_track_motion(points: np.ndarray, cond_tracks: np.ndarray) -> np.ndarray:
    """Tracks (T, N, 3) [m]: each of the N points (N, 3) [m] follows the displacement
    of its nearest conditioning track (T, k, 3) [m], nearest at frame 0."""
    d2 = ((points[:, None, :] - cond_tracks[0][None, :, :]) ** 2).sum(-1)  # (N, k)
    nearest = d2.argmin(axis=1)                                            # (N,)
    motion = cond_tracks - cond_tracks[:1]                                 # (T, k, 3)
    return points[None] + motion[:, nearest]                               # (T, N, 3)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("inputs", help="an inputs folder (pz bench export-inputs)")
    ap.add_argument("--out", required=True, help="the predictions folder to write (.zarr)")
    ap.add_argument("--name", default="numpy-nearest-track", help="the entry's name")
    args = ap.parse_args(argv)

    inputs = read_inputs(args.inputs)  # the manifest: split, S, points per scene
    card = {"name": args.name, "parameters": 0, "training_data": "none",
            "code": "https://example.org/pointzero/examples/submit_numpy.py"}
    with PredictionsWriter(args.out, card, samples=inputs.samples,
                           num_points=inputs.num_points, split=inputs.split) as writer:
        for scene in inputs.scenes():  # world frame [m], as the benchmark scores
            tracks = nearest_track_motion(scene.points.astype(np.float64),
                                          scene.cond_tracks.astype(np.float64))
            assert tracks.shape == (scene.num_frames, len(scene.points), 3)
            # a deterministic model: its S samples are all the same prediction
            writer.add(scene.episode_id, np.repeat(tracks[None], inputs.samples, axis=0))
    print(f"{len(inputs)} scenes, {inputs.samples} samples each -> {args.out}")
    return {"out": args.out, "scenes": len(inputs)}


if __name__ == "__main__":
    main()
