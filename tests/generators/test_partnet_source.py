"""PartNet-Mobility as the articulated generator's source (``source=partnet``): the
config, the joint choice, the meshes' own textures, the collision check between
parts and the motion gate, on objects in the PartNet layout
(tests/factories.py ``write_partnet_objects``)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from generators.articulated import GENERATOR, ArticulatedConfig
from generators.articulated.kinematics import movable_joints, record_kinematics
from generators.articulated.overlap import inside_mesh, surface_points
from generators.articulated.sampling import sample_object
from pz_dataset.config import ConfigError, from_dict, to_dict
from pz_dataset.errors import Rejected
from tests.factories import DOOR_KD, TEXTURE_RGB, write_partnet_objects

SMALL = {"num_frames": 5, "min_moving_points": 10, "min_moving_flow_px": 1.0,
         "observer": {"camera": {"height": 48, "width": 48}, "gates": {"min_points": 30}}}


@pytest.fixture(scope="module")
def roots(tmp_path_factory):
    """One root per usable object (100 textured, 101 colliding door, 102 small
    motion) and one with every object."""
    out = {"all": write_partnet_objects(tmp_path_factory.mktemp("all"))}
    for name in ("100", "101", "102"):
        out[name] = write_partnet_objects(tmp_path_factory.mktemp(name), names=(name,))
    return out


def config(root, **extra) -> ArticulatedConfig:
    data = json.loads(json.dumps(SMALL))
    data.update({"source": "partnet", "partnet": {"root": str(root), "up": "z"}}, **extra)
    return from_dict(ArticulatedConfig, data)


# --- config -----------------------------------------------------------------------------


def test_source_partnet_and_the_old_flat_keys(roots):
    new = config(roots["100"])
    assert new.partnet_settings().root == str(roots["100"]) and new.partnet_settings().up == "z"
    old = from_dict(ArticulatedConfig, {"partnet_root": str(roots["100"]), "partnet_up": "z"})
    assert old.partnet_settings() == new.partnet_settings()  # the old keys: aliases
    assert from_dict(ArticulatedConfig, {}).partnet_settings() is None
    with pytest.raises(ConfigError, match="partnet_root is the old name of partnet.root"):
        from_dict(ArticulatedConfig, {"partnet_root": "a", "partnet": {"root": "b"}})
    with pytest.raises(ConfigError, match='source = "partnet" needs partnet.root'):
        from_dict(ArticulatedConfig, {"source": "partnet"})
    with pytest.raises(ConfigError, match="source"):
        from_dict(ArticulatedConfig, {"source": "shapenet"})
    with pytest.raises(ConfigError, match="partnet.root /nowhere/pn is not a folder"):
        from_dict(ArticulatedConfig, {"source": "partnet", "partnet": {"root": "/nowhere/pn"}})
    with pytest.raises(ConfigError, match="partnet_root /nowhere/pn is not a folder"):
        from_dict(ArticulatedConfig, {"partnet_root": "/nowhere/pn"})
    # new keys at their defaults stay out of the serialized config (episodes keep their meta)
    assert not {"source", "partnet"} & set(to_dict(ArticulatedConfig()))
    assert to_dict(new)["source"] == "partnet" and to_dict(new)["partnet"]["up"] == "z"


# --- the joint choice ------------------------------------------------------------------


def test_only_revolute_and_prismatic_joints_with_a_range_move(tmp_path):
    """Object 102 plus a continuous knob: the knob is never the joint that moves."""
    root = write_partnet_objects(tmp_path, names=("102",))
    urdf = root / "102" / "mobility.urdf"
    (root / "102" / "textured_objs" / "knob.obj").write_text(
        (root / "102" / "textured_objs" / "body.obj").read_text())
    text = urdf.read_text().replace(
        "</robot>", '<link name="knob"><visual><geometry><mesh filename="textured_objs/knob.obj"/>'
        '</geometry></visual></link><joint name="joint_9" type="continuous"><origin xyz="0 0 1.2"/>'
        '<axis xyz="0 0 1"/><parent link="body"/><child link="knob"/></joint></robot>')
    urdf.write_text(text)
    cfg = config(root)
    movers = set()
    for seed in range(12):
        rng = np.random.default_rng(seed)
        obj = sample_object(cfg, rng)
        try:
            kin = record_kinematics(cfg, obj, rng)
        except Rejected:
            continue
        assert kin.joint_range[0] <= min(kin.q_start, kin.q_target)
        assert max(kin.q_start, kin.q_target) <= kin.joint_range[1]
        movers.add(kin.body_name(kin.bodies.index(int(kin.model.jnt_bodyid[kin.mover]))))
    assert movers == {"panel"}
    assert len(movable_joints(kin.model, obj)) == 1 and kin.model.njnt == 2


def test_a_helper_link_without_visuals_moves_the_part_it_carries(tmp_path):
    """Object 103: the helper slides (the one movable joint), its cap rides on it; the
    cap is the moving part, its points translate along the axis by the commanded
    distance, the body's stay put."""
    root = write_partnet_objects(tmp_path, names=("103",))
    cfg = config(root)
    [ep] = _episodes(cfg, 1)
    ph = ep.meta["physics"]
    assert (ph["moving_part"], ph["joint_type"]) == ("helper_cap", "prismatic")
    idx = np.nonzero(ep.point_part == ph["moving_part_id"])[0]
    assert len(idx) >= 10
    axis = np.asarray(ph["joint_axis_world"])
    moved = (ep.tracks[-1, idx] - ep.tracks[0, idx]).astype(np.float64)
    np.testing.assert_allclose(moved, np.outer(np.full(len(idx), ph["q_target"] - ph["q_start"]),
                                               axis), atol=1e-5)
    still = ep.tracks[:, ep.point_part == 0].astype(np.float64)
    assert np.abs(still - still[:1]).max() < 1e-6
    np.testing.assert_allclose(ep.actuators[-1, 0, :3] - ep.actuators[0, 0, :3], moved[0],
                               atol=1e-5)  # the gripper holds the cap


# --- collisions between parts ------------------------------------------------------------


def test_the_inside_test_tells_inside_from_outside():
    """Warp's winding-number query: inside a closed box, outside it, and inside a box
    whose top is missing (an open mesh)."""
    import trimesh

    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    pts = np.array([[0.0, 0, 0], [0.4, -0.3, 0.2], [0.7, 0, 0], [0, 0, -3.0], [0.3, 0.3, -0.45]])
    np.testing.assert_array_equal(inside_mesh(pts, (v, f)), [True, True, False, False, True])
    open_top = f[np.abs(v[f][:, :, 2].mean(1) - 0.5) > 1e-9]  # the top's two faces removed
    assert len(open_top) == 10
    np.testing.assert_array_equal(inside_mesh(pts[[0, 2, 4]], (v, open_top)), [True, False, True])
    assert inside_mesh(np.zeros((0, 3)), (v, f)).shape == (0,)
    pts = surface_points(v, f, 60)
    assert pts.shape == (60, 3) and np.allclose(np.abs(pts).max(axis=1), 0.5)


def test_a_door_that_swings_into_the_body_is_rejected(roots):
    cfg = config(roots["101"])
    for seed in range(4):
        rng = np.random.default_rng(seed)
        with pytest.raises(Rejected, match="door lies inside base") as err:
            record_kinematics(cfg, sample_object(cfg, rng), rng)
        assert err.value.reason == "parts_collide"


def test_parts_that_slide_out_or_swing_away_pass(roots):
    """Object 100's drawer starts inside the (solid) body as modelled: only overlap
    beyond the rest pose counts; its door opens outwards."""
    cfg = config(roots["100"])
    for seed in range(6):
        rng = np.random.default_rng(seed)
        record_kinematics(cfg, sample_object(cfg, rng), rng)  # no Rejected


# --- the meshes' own textures ------------------------------------------------------------


def _episodes(cfg, n, seeds=range(40)):
    out = []
    for seed in seeds:
        try:
            out.append(GENERATOR.generate(cfg, seed=seed, episode_id=f"e{seed}"))
        except Rejected:
            continue
        if len(out) == n:
            break
    return out


def test_the_meshes_own_textures_are_drawn(roots):
    [ep] = _episodes(config(roots["100"]), 1)
    ph = ep.meta["physics"]
    assert ph["mesh_looks"] == {"image": 1, "colour": 1, "none": 1}
    assert ph["procedural_texture"] is True  # the drawer has no material
    u, v = np.rint(ep.track_uv).astype(int).T
    rgb = ep.rgb[0, v, u].astype(np.float64)  # (N, 3) each tracked point's pixel, frame 0
    body, door = rgb[ep.point_part == 0], rgb[ep.point_part == 1]  # (parts in URDF order)
    assert len(body) > 20 and len(door) > 10
    # the body's map_Kd image is red, the door's Kd green: shaded, but the hue holds
    for pixels, colour in ((body, TEXTURE_RGB), (door, DOOR_KD)):
        assert np.mean(np.argmax(pixels, axis=1) == int(np.argmax(colour))) > 0.95
        top = np.sort(pixels, axis=1)
        assert np.mean(top[:, 2] > 1.5 * top[:, 1]) > 0.9  # not a grey


def test_textured_partnet_episodes_are_deterministic(roots):
    cfg = config(roots["100"])
    a, b = _episodes(cfg, 1), _episodes(cfg, 1)
    for name, arr in a[0].arrays().items():
        np.testing.assert_array_equal(arr, b[0].arrays()[name], err_msg=name)
    assert a[0].meta == b[0].meta


# --- the motion gate: the paper's optical-flow rejection ------------------------------------


def test_motion_too_small_in_the_image_is_rejected(roots):
    """Object 102's panel slides 1.5 % of the height: its 2D flow, from the exact
    tracks, stays under the observer's gate (99th percentile of every point's,
    ``no_motion``) or the moving part's (mean of its points', ``invisible_motion``)."""
    cfg = config(roots["102"], min_moving_flow_px=3.0)
    reasons = []
    for seed in range(4):
        with pytest.raises(Rejected) as err:
            GENERATOR.generate(cfg, seed=seed, episode_id=f"s{seed}")
        reasons.append(err.value.reason)
    assert set(reasons) <= {"no_motion", "invisible_motion"}


def test_an_unusable_object_is_a_rejected_sample(roots):
    cfg = config(roots["all"])
    reasons = set()
    for seed in range(30):
        try:
            GENERATOR.generate(cfg, seed=seed, episode_id=f"a{seed}")
            reasons.add("ok")
        except Rejected as exc:
            reasons.add(exc.reason)
        if {"ok", "partnet_unusable"} <= reasons:
            break
    assert {"ok", "partnet_unusable"} <= reasons


def test_a_linked_object_folder_is_not_followed(roots, tmp_path):
    from generators.articulated.partnet import PartnetError, load_partnet

    (tmp_path / "9").symlink_to(roots["100"] / "100", target_is_directory=True)
    with pytest.raises(PartnetError, match="is a link") as err:
        load_partnet(tmp_path / "9", up="z")
    assert err.value.code == "link"


def test_a_root_given_through_a_link_reads_the_same_materials(roots, tmp_path):
    """The user's own path to the copy may pass through a link (only links inside the
    copy are refused): the object's materials load as they do without it."""
    from generators.articulated.partnet import load_partnet

    (tmp_path / "copy").symlink_to(roots["100"], target_is_directory=True)
    looks = {"image": 1, "colour": 1, "none": 1}
    assert load_partnet(tmp_path / "copy" / "100", up="z").looks == looks
    assert load_partnet(roots["100"] / "100", up="z").looks == looks


def test_an_obj_whose_mtl_is_missing_has_no_look_of_its_own(tmp_path):
    """The body's OBJ has uv and names body.mtl, which is gone: trimesh then makes a
    placeholder material; the body counts as without a look (procedural texture)."""
    from generators.articulated.partnet import load_partnet

    root = write_partnet_objects(tmp_path, names=("100",))
    (root / "100" / "textured_objs" / "body.mtl").unlink()
    spec = load_partnet(root / "100", up="z")
    assert spec.looks == {"image": 0, "colour": 1, "none": 2}
    assert spec.base_looks == ()  # the base: one mesh with the procedural texture


def test_a_broken_texture_image_leaves_the_mtl_colour(tmp_path):
    from generators.articulated.partnet import load_partnet

    root = write_partnet_objects(tmp_path, names=("100",))
    (root / "100" / "images" / "texture_0.png").write_bytes(b"\x89PNG\r\n\x1a\nnot a png")
    assert load_partnet(root / "100", up="z").looks == {"image": 0, "colour": 2, "none": 1}
