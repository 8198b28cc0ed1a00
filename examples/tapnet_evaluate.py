"""Run tapnet's own TAPVid-3D evaluation (``evaluate_model.py``) on our clips.

``pz convert DATA --to tapvid3d --layout tapnet --out GT`` writes clips in tapnet's
layout (``GT/<source>/<clip>.npz``, one source per category) with the split lists in
``GT/splits.json``. tapnet's script takes the same folders, but its split lists are
Python constants that name only its own sources (``adt``, ``pstudio``,
``drivetrack``), so it cannot look ours up. This script adds the lists of
``GT/splits.json`` to tapnet's split module, in memory, and then runs tapnet's
``main`` unchanged with tapnet's own flags; tapnet logs the metrics per source and
averaged over the sources. Nothing of tapnet is copied here: it is imported.

It needs tapnet's evaluation code importable, which is not on PyPI: a checkout of
google-deepmind/tapnet on ``PYTHONPATH`` (its ``tapnet/tapvid3d`` folder is enough)
and the packages of its ``tapvid3d_eval`` extra (einops, absl-py, tqdm, pillow,
numpy), or ``pip install "tapnet[tapvid3d_eval] @ git+<tapnet's repository>"``
(which pulls jax too).

Usage::

    PYTHONPATH=/path/to/tapnet python examples/tapnet_evaluate.py \\
        --tapvid3d_dir=GT --tapvid3d_predictions=PRED \\
        --data_sources_to_evaluate=rigid [--use_minival=False] [--depth_scalings=median]
"""

from __future__ import annotations

import sys

from pz_dataset.tapvid3d_layout import read_splits


def register_splits(root: str) -> tuple[str, ...]:
    """Add the split lists of ``root/splits.json`` to tapnet's ``MINIVAL_FILES`` and
    ``FULL_EVAL_FILES`` (in memory); returns the sources added.

    Raises:
        ValueError: a source that tapnet's lists already hold (its own data) with
            other files.
    """
    from tapnet.tapvid3d.splits import tapvid3d_splits

    lists = read_splits(root)
    for split, table in (("minival", tapvid3d_splits.MINIVAL_FILES),
                         ("full_eval", tapvid3d_splits.FULL_EVAL_FILES)):
        for source in lists.sources:
            names = list(lists.files(split, source))
            if source in table and table[source] != names:
                raise ValueError(f"{root}: source {source!r} is one of tapnet's own; "
                                 "rename it")
            table[source] = names
    return lists.sources


def main(argv: list[str] | None = None) -> None:
    """Parse tapnet's flags, register ``--tapvid3d_dir``'s split lists, run tapnet's
    ``main`` (absl's ``app.run``: it exits)."""
    from absl import app, flags
    from tapnet.tapvid3d.evaluation import evaluate_model

    def run(args: list[str]) -> None:
        register_splits(flags.FLAGS.tapvid3d_dir)
        evaluate_model.main(args)

    app.run(run, argv=sys.argv if argv is None else argv)


if __name__ == "__main__":
    main()
