"""The Foxglove layout shipped in docs/foxglove/: valid JSON whose panels name
only topics that our MCAP episodes carry."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pz_dataset.io.mcap_episodes import VIEW_TOPICS

LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "pointzero-layout.json"


def _strings(node) -> list[str]:
    if isinstance(node, dict):
        return [s for k, v in node.items() for s in [k, *_strings(v)]]
    if isinstance(node, list):
        return [s for v in node for s in _strings(v)]
    return [node] if isinstance(node, str) else []


def _leaves(tree) -> list[str]:
    if isinstance(tree, str):
        return [tree]
    assert set(tree) >= {"first", "second", "direction"}, tree
    assert tree["direction"] in ("row", "column")
    return _leaves(tree["first"]) + _leaves(tree["second"])


@pytest.fixture(scope="module")
def layout() -> dict:
    return json.loads(LAYOUT.read_text())


def test_layout_is_a_foxglove_layout(layout):
    assert set(layout) >= {"configById", "layout", "globalVariables", "userNodes",
                           "playbackConfig"}
    panels = _leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])
    kinds = sorted(p.split("!")[0] for p in panels)
    assert kinds == ["3D", "Image", "Image", "RawMessages"]


def test_layout_opens_image_depth_and_tracks(layout):
    conf = layout["configById"]
    images = {c["imageMode"]["imageTopic"] for k, c in conf.items() if k.startswith("Image!")}
    assert images == {"/camera/rgb", "/camera/depth"}
    three_d = next(c for k, c in conf.items() if k.startswith("3D!"))
    assert three_d["followTf"] == "world"
    assert three_d["topics"]["/tracks"]["visible"] is True
    assert three_d["topics"]["/tracks"]["colorField"] == "displacement"
    assert "/conditioning" in three_d["topics"]


def test_layout_names_only_topics_our_mcap_episodes_carry(layout, dataset_dir, tmp_path):
    pytest.importorskip("foxglove")
    from mcap.reader import make_reader

    import pz_dataset
    from pz_dataset.io.mcap_episodes import write_episode_mcap

    ep = pz_dataset.open(dataset_dir)[0]
    write_episode_mcap(ep, tmp_path / "ep.mcap")
    with open(tmp_path / "ep.mcap", "rb") as f:
        written = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert set(VIEW_TOPICS) | {"/episode/meta"} <= written
    named = {s for s in _strings(layout) if s.startswith("/")}
    assert named, "the layout names no topic"
    assert named <= written, f"topics not in our MCAP episodes: {sorted(named - written)}"
