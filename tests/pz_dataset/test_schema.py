from pathlib import Path

import numpy as np
import pytest

from pz_dataset.episode import Episode
from pz_dataset.schema import (
    EPISODE_FIELDS,
    FIELD_NAMES,
    SchemaError,
    infer_dims,
    markdown_table,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "format.md"


def test_docs_embed_the_schema_table():
    text = DOC.read_text()
    begin, end = "<!-- schema:begin -->\n", "<!-- schema:end -->"
    assert begin in text and end in text
    embedded = text.split(begin, 1)[1].split(end, 1)[0]
    assert embedded == markdown_table(), "run `make docs` to refresh docs/format.md"


def test_every_field_is_documented_once():
    table = markdown_table()
    for name in FIELD_NAMES:
        assert table.count(f"| `{name}` |") == 1


def shapes(T=4, H=8, W=10, N=5, Na=2, G=0):
    dims = {"T": T, "H": H, "W": W, "N": N, "Na": Na, "G": G}
    return {f.name: f.resolve_shape(dims) for f in EPISODE_FIELDS}


def test_infer_dims_reads_sizes():
    assert infer_dims(shapes()) == {"T": 4, "H": 8, "W": 10, "N": 5, "Na": 2, "G": 0}


def test_infer_dims_names_disagreeing_field():
    s = shapes()
    s["visible"] = (4, 6)
    with pytest.raises(SchemaError, match="visible.*N=6.*N=5"):
        infer_dims(s)


def test_infer_dims_rank_and_fixed_sizes():
    s = shapes()
    s["K"] = (3, 4)
    with pytest.raises(SchemaError, match="K"):
        infer_dims(s)
    s = shapes()
    s["tracks"] = (4, 5)
    with pytest.raises(SchemaError, match="tracks.*rank 2"):
        infer_dims(s)


def test_conditioning_count_range():
    with pytest.raises(SchemaError, match="Na=4"):
        infer_dims(shapes(Na=4))
    with pytest.raises(SchemaError, match="Na=0"):
        infer_dims(shapes(Na=0))


def test_from_arrays_rejects_lossy_and_unknown(dataset_dir):
    import pz_dataset

    ep = pz_dataset.open(dataset_dir)[0]
    arrays = ep.arrays()
    with pytest.raises(SchemaError, match="bogus"):
        Episode.from_arrays(ep.meta, bogus=np.zeros(3), **arrays)
    bad = dict(arrays, rgb=arrays["rgb"].astype(np.float32))
    with pytest.raises(SchemaError, match="rgb"):
        Episode.from_arrays(ep.meta, **bad)
    bad = dict(arrays, instance=arrays["instance"].astype(np.int64) - 1)
    with pytest.raises(SchemaError, match="instance.*fit"):
        Episode.from_arrays(ep.meta, **bad)
    missing = dict(arrays)
    del missing["visible"]
    with pytest.raises(SchemaError, match="visible: missing"):
        Episode.from_arrays(ep.meta, **missing)
    meta = dict(ep.meta)
    del meta["seed"]
    with pytest.raises(SchemaError, match="seed"):
        Episode.from_arrays(meta, **arrays)
    with pytest.raises(SchemaError, match="category"):
        Episode.from_arrays({**ep.meta, "category": "fluid"}, **arrays)
    # float64 input is accepted and stored as float32
    ok = Episode.from_arrays(ep.meta, **dict(arrays, tracks=arrays["tracks"].astype(np.float64)))
    assert ok.tracks.dtype == np.float32
