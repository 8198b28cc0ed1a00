"""PartNet-Mobility loading, on a fixture in the dataset's folder layout
(tests/partnet_fixture.py)."""

import numpy as np
import pytest

from generators.articulated import GENERATOR, ArticulatedConfig
from generators.articulated.partnet import find_objects, load_partnet
from generators.registry import Rejected
from pz_dataset.config import from_dict
from pz_dataset.validate import check_episode
from tests.partnet_fixture import write_partnet_fixture


@pytest.fixture(scope="module")
def partnet_root(tmp_path_factory):
    """One y-up object: a cabinet body, a door (revolute) and a drawer (prismatic)."""
    return write_partnet_fixture(tmp_path_factory.mktemp("partnet"))


def test_load_partnet(partnet_root):
    [folder] = find_objects(partnet_root)
    spec = load_partnet(folder, up="y")
    assert spec.family == "partnet:StorageFurniture:40147"
    assert sorted(p.joint_type for p in spec.parts) == ["hinge", "slide"]
    v = spec.base_mesh[0]
    assert abs(v[:, 2].min()) < 1e-9 and abs(v[:, 2].max() - 1.0) < 1e-9  # z up, unit height
    slide = next(p for p in spec.parts if p.joint_type == "slide")
    assert abs(slide.range[1] - 0.3) < 1e-9  # the body is 1 unit tall already


def test_generate_from_partnet(partnet_root):
    cfg = from_dict(ArticulatedConfig, {
        "partnet_root": str(partnet_root), "min_moving_points": 10, "min_moving_flow_px": 1.0,
        "observer": {"camera": {"height": 64, "width": 64}, "gates": {"min_points": 40}}})
    eps = []
    for seed in range(40):
        try:
            eps.append(GENERATOR.generate(cfg, seed=seed, episode_id=f"p{seed}"))
        except Rejected:
            continue
        if len(eps) == 3:
            break
    assert eps, "every PartNet sample was rejected"
    for ep in eps:
        assert ep.meta["subtype"].startswith("partnet:StorageFurniture")
        assert check_episode(ep) == []
        ph = ep.meta["physics"]
        idx = np.nonzero(ep.point_part == ph["moving_part_id"])[0]
        rel = ep.tracks[:, idx].astype(np.float64) - np.asarray(ph["joint_anchor_world"])
        axis = np.asarray(ph["joint_axis_world"])
        along = rel @ axis
        if ph["joint_type"] == "revolute":
            radial = np.linalg.norm(rel - along[..., None] * axis, axis=-1)
            assert np.abs(radial - radial[:1]).max() < 1e-5
        else:
            np.testing.assert_allclose(along[-1] - along[0], ph["q_target"] - ph["q_start"],
                                       atol=1e-5)


def test_broken_partnet_folder_says_what_is_wrong(partnet_root, tmp_path):
    import shutil

    bad = tmp_path / "root" / "1"
    shutil.copytree(partnet_root / "40147", bad)
    (bad / "textured_objs" / "original-2.obj").unlink()
    with pytest.raises(ValueError, match="link_1 refers to missing"):
        load_partnet(bad)
    with pytest.raises(ValueError, match="no <id>/mobility.urdf"):
        find_objects(tmp_path / "root" / "1" / "textured_objs")
