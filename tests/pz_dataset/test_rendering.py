"""Lighting, materials, textures and rooms of the observer's renderer (issue 20)."""

import dataclasses

import numpy as np
import pytest
from PIL import Image

from pz_dataset.observe.appearance import (
    AppearanceConfig,
    Lighting,
    LightingConfig,
    Shader,
    encode_srgb8,
    linear_to_srgb,
    srgb_to_linear,
)
from pz_dataset.observe.camera import CameraConfig
from pz_dataset.observe.observer import GateConfig, ObserverConfig, observe
from pz_dataset.observe.render import SceneMesh
from pz_dataset.observe.scene import Appearance, MeshObject, SceneTrajectory
from pz_dataset.observe.surroundings import (
    SurroundingsConfig,
    add_surroundings,
    box_mesh,
    quad_mesh,
)
from pz_dataset.observe.textures import PATTERNS, procedural_texture

T = 4
GRAY = 0.5


def _static(name, v, f, instance=0, color=GRAY):
    return MeshObject(name, f, v, np.tile(np.eye(4), (T, 1, 1)), instance,
                      appearance=Appearance(colors=np.full((len(v), 3), color)))


def _floor(half=2.0):
    v, f = quad_mesh([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]])
    return _static("floor", v, f)


def _light(pos, ambient=0.3, ao_radius=0.2):
    return Lighting(positions=np.array([pos], dtype=float), colors=np.ones((1, 3)),
                    ref_distance=np.array([np.linalg.norm(pos)]), radius=np.zeros(1),
                    ambient=ambient, sky=np.ones(3), ground=np.ones(3),
                    background=np.zeros((2, 3)), ao_radius=ao_radius)


def _shade_rays(objects, light, origin, targets, **lighting):
    """Linear color of rays from ``origin`` to each target point, with a flat-material shader."""
    scene = SceneTrajectory(10.0, objects)
    mesh = SceneMesh(scene)
    d = np.asarray(targets, dtype=float) - origin
    hits = mesh.cast(0, np.asarray(origin, dtype=float), d)
    assert (hits.face >= 0).all()
    n = len(scene.objects)
    shader = Shader(mesh, light, np.full(n, 1.0), np.zeros(n),
                    LightingConfig(**lighting), np.random.default_rng(0))
    return shader.shade(0, hits, np.asarray(origin, dtype=float), d, mesh.vertices(0),
                        np.zeros((len(d), 3)))


def test_shadowed_point_is_darker_than_with_the_occluder_removed():
    v, f = box_mesh(np.array([-0.2, -0.2, 0.5]), np.array([0.2, 0.2, 0.52]))
    plate = _static("plate", v, f)
    light = _light([0.0, 0.0, 2.0], ambient=0.3)
    origin, target = [2.0, 0.0, 0.2], [[0.0, 0.0, 0.0]]  # the camera looks under the plate
    shadowed = _shade_rays([_floor(), plate], light, origin, target, ao_rays=0)
    lit = _shade_rays([_floor()], light, origin, target, ao_rays=0)
    albedo = srgb_to_linear(GRAY)
    np.testing.assert_allclose(shadowed, albedo * 0.3, rtol=1e-6)  # ambient only
    np.testing.assert_allclose(lit, albedo * (0.3 + 0.7), rtol=1e-6)  # + light at normal incidence
    off = _shade_rays([_floor(), plate], light, origin, target, ao_rays=0, shadows=False)
    np.testing.assert_allclose(off, lit, rtol=1e-6)


def test_ambient_occlusion_darkens_a_corner():
    wall_v, wall_f = quad_mesh([[0, -2, 0], [0, 2, 0], [0, 2, 2], [0, -2, 2]])
    objects = [_floor(), _static("wall", wall_v, wall_f)]
    light = _light([1.0, 0.0, 2.0], ambient=1.0, ao_radius=0.3)
    targets = [[0.01, 0.0, 0.0], [0.05, 0.3, 0.0], [1.0, 0.0, 0.0], [1.2, -0.5, 0.0]]
    c = _shade_rays(objects, light, [2.0, 0.0, 1.5], targets, ao_rays=32)[:, 0]
    far = srgb_to_linear(GRAY)
    np.testing.assert_allclose(c[2:], far, rtol=1e-6)  # nothing within reach: no occlusion
    assert c[0] < 0.75 * far and c[1] < 0.9 * far
    assert c[0] < c[1]  # the nearer the wall, the darker


def test_srgb_encoding():
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)
    assert np.all(np.diff(linear_to_srgb(x)) > 0)
    assert encode_srgb8(np.array([0.0, 0.5, 1.0, 3.0, -1.0])).tolist() == [0, 188, 255, 255, 0]
    codes = np.arange(256)
    np.testing.assert_array_equal(encode_srgb8(srgb_to_linear(codes / 255.0)), codes)
    assert encode_srgb8(np.array([0.2140])).tolist() == [127]  # linear 0.214 is mid-gray


def _moving_box(instance=1, color=(0.8, 0.3, 0.2)):
    v, f = box_mesh(np.full(3, -0.06), np.full(3, 0.06))
    poses = np.tile(np.eye(4), (T, 1, 1))
    poses[:, :3, 3] = [[0.03 * t, 0.0, 0.06] for t in range(T)]
    return MeshObject("box", f, v, poses, instance,
                      appearance=Appearance(colors=np.tile(color, (len(v), 1))))


def _cfg(**kw):
    base = ObserverConfig(camera=CameraConfig(height=40, width=40, distance_m=(0.8, 0.8),
                                              elevation_deg=(45, 45), fov_deg=(50, 50)),
                          gates=GateConfig(min_points=20))
    return dataclasses.replace(base, **kw)


def _scene(instance=1):
    return SceneTrajectory(10.0, [_moving_box(instance), _floor()], center=np.array([0, 0, .06]))


def test_supersampling_changes_color_only():
    one = observe(_scene(), _cfg(), np.random.default_rng(3)).arrays
    four = observe(_scene(), _cfg(supersample=2), np.random.default_rng(3)).arrays
    for k in one:
        if k != "rgb":
            np.testing.assert_array_equal(one[k], four[k], err_msg=k)
    assert not np.array_equal(one["rgb"], four["rgb"])
    # averaging in the pixel smooths: neighbour differences shrink overall
    def rough(a):
        return np.abs(np.diff(a[0].astype(float), axis=1)).mean()
    assert rough(four["rgb"]) < rough(one["rgb"])


def test_same_seed_same_arrays_with_every_feature_on():
    cfg = _cfg(supersample=2, lighting=LightingConfig(num_lights_probs=(0, 1)),
               surroundings=SurroundingsConfig(num_distractors=(3, 3)))
    a = observe(_scene(), cfg, np.random.default_rng(11)).arrays
    b = observe(_scene(), cfg, np.random.default_rng(11)).arrays
    c = observe(_scene(), cfg, np.random.default_rng(12)).arrays
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    assert not np.array_equal(a["rgb"], c["rgb"])


@pytest.mark.parametrize("table_prob", [0.0, 1.0])
def test_room_is_background_and_keeps_the_scene_ids(table_prob):
    room = SurroundingsConfig(table_prob=table_prob, num_distractors=(3, 3))
    plain = observe(_scene(7), _cfg(surroundings=SurroundingsConfig(mode="none")),
                    np.random.default_rng(4)).arrays
    roomy = observe(_scene(7), _cfg(surroundings=room), np.random.default_rng(4)).arrays
    assert set(np.unique(roomy["instance"])) <= {0, 7}
    assert (roomy["point_instance"] == 7).all()
    # the same camera sees the same object pixels; the room adds background depth only
    np.testing.assert_array_equal(roomy["instance"] == 7, plain["instance"] == 7)
    fg = roomy["instance"] == 7
    np.testing.assert_array_equal(roomy["depth"][fg], plain["depth"][fg])
    assert (roomy["depth"] > 0).all()  # a closed room: every ray hits something


def test_add_surroundings_table_and_distractors():
    scene = _scene()
    cam = np.eye(4)
    cam[:3, 3] = [0.8, 0.0, 0.6]
    out = add_surroundings(scene, SurroundingsConfig(table_prob=1.0, num_distractors=(3, 3)),
                           cam, np.array([[0.0, 1.0, 1.5]]), np.random.default_rng(0))
    assert out.objects[0] is scene.objects[0]  # the object itself is untouched
    assert all(o.instance == 0 and o.is_static for o in out.objects[1:])
    names = [o.name for o in out.objects]
    assert "floor" not in names and "table_top" in names and names.count("table_leg") == 4
    top = out.objects[names.index("table_top")].world_vertices(0)
    assert top[:, 2].max() == pytest.approx(0.0)  # the support plane is the table top
    moving = np.concatenate([scene.objects[0].world_vertices(t) for t in range(T)])
    assert (top[:, :2].min(0) < moving[:, :2].min(0)).all()
    assert (top[:, :2].max(0) > moving[:, :2].max(0)).all()
    floor_z = out.objects[names.index("room_floor")].world_vertices(0)[:, 2]
    assert floor_z.max() < -0.6  # the room floor is a table height below
    walls = np.concatenate([out.objects[names.index(f"wall{k}")].world_vertices(0)
                            for k in range(4)])
    r = np.linalg.norm(walls[:, :2] - 0, axis=1).min()
    assert r > np.linalg.norm(cam[:2, 3])  # the camera is inside the room
    for o in out.objects:
        if o.name.startswith("distractor"):
            v = o.world_vertices(0)
            assert v[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # standing on the table
            assert ((v[:, :2].max(0) < moving[:, :2].min(0)) |
                    (v[:, :2].min(0) > moving[:, :2].max(0))).any()  # off the footprint
    assert SurroundingsConfig(mode="none") and add_surroundings(
        scene, SurroundingsConfig(mode="none"), cam, np.zeros((1, 3)),
        np.random.default_rng(0)) is scene


def test_texture_dir(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="empty"):
        _cfg(appearance=AppearanceConfig(texture_dir=str(empty))).validate()
    with pytest.raises(FileNotFoundError, match="not a folder"):
        AppearanceConfig(texture_dir=str(tmp_path / "missing")).validate()
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "a.png").write_bytes(b"not an image")
    box = _moving_box()
    box.appearance = Appearance(texture=np.zeros((4, 4, 3)), uv=np.zeros((len(box.faces), 3, 2)))
    scene = SceneTrajectory(10.0, [box, _floor()], center=np.array([0, 0, .06]))
    cfg = _cfg(appearance=AppearanceConfig(texture_dir=str(broken), texture_prob=1.0,
                                           specular=(0, 0)),
               lighting=LightingConfig(ambient=(1, 1), ao_rays=0, sky_saturation=(0, 0),
                                       ground_ambient=(1, 1), exposure=(1, 1)),
               surroundings=SurroundingsConfig(mode="none"))
    with pytest.raises(FileNotFoundError, match="no readable image in .*broken"):
        observe(scene, cfg, np.random.default_rng(0))
    good = tmp_path / "good"
    good.mkdir()
    Image.new("RGB", (8, 8), (40, 160, 90)).save(good / "green.png")
    (good / "notes.txt").write_text("not an image either")
    cfg = dataclasses.replace(cfg, appearance=dataclasses.replace(cfg.appearance,
                                                                  texture_dir=str(good)))
    obs = observe(scene, cfg, np.random.default_rng(0)).arrays
    px = obs["rgb"][0][obs["instance"][0] == 1]
    assert len(px) > 20
    assert np.abs(px.astype(int) - [40, 160, 90]).max() <= 1  # the image, under flat light


@pytest.mark.parametrize("family", PATTERNS)
def test_texture_families_tile_and_stay_in_range(family):
    rng = np.random.default_rng(5)
    img = procedural_texture(rng, size=64, patterns=(family,))
    assert img.shape == (64, 64, 3) and img.min() >= 0 and img.max() <= 1
    inner = np.abs(np.diff(img, axis=1)).mean(axis=(0, 2)).max()
    seam = np.abs(img[:, 0] - img[:, -1]).mean()
    assert seam <= inner + 1e-9  # wrapping around is no bigger a step than any inside
    other = procedural_texture(np.random.default_rng(6), size=64, patterns=(family,))
    assert not np.array_equal(img, other)


#: each family's texture of seed 11 at 64 x 64 (SHA-256 of the float64 bytes, first 16
#: hex digits), recorded before the textures were computed one channel at a time: every
#: episode's room depends on these values (the generators' checksums too)
TEXTURE_DIGESTS = {
    "solid": "ea7e0ea4d067a27d", "checker": "a07c49aaaa4a455f",
    "stripes": "f84f4532f4377a69", "dots": "006a9d10b84cc557",
    "noise": "6ad19ee372e44e03", "wood": "72b2004a30d3cfa7",
    "fabric": "abf4d73537b9866f", "marble": "712d8407b221e159",
}


@pytest.mark.parametrize("family", PATTERNS)
def test_texture_values_are_the_recorded_ones(family):
    import hashlib

    img = procedural_texture(np.random.default_rng(11), size=64, patterns=(family,))
    assert img.dtype == np.float64 and img.flags.c_contiguous
    assert hashlib.sha256(img.tobytes()).hexdigest()[:16] == TEXTURE_DIGESTS[family]


def test_unknown_texture_family():
    with pytest.raises(ValueError, match="unknown texture patterns"):
        procedural_texture(np.random.default_rng(0), patterns=("plaid",))
