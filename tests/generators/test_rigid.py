"""The rigid-drop generator: physics checks, determinism, shapes, configs."""

import numpy as np
import pytest

from generators.registry import Rejected
from generators.rigid import GENERATOR, RigidConfig
from generators.rigid.sampling import Body
from generators.rigid.shapes import FAMILIES, make_shape, user_shape
from generators.rigid.sim import simulate
from pz_dataset.config import ConfigError, from_dict, load_config
from pz_dataset.validate import check_episode

SMALL = {"observer": {"camera": {"height": 64, "width": 64}, "gates": {"min_points": 40}}}


def small(**kw) -> RigidConfig:
    data = {**SMALL, **kw}
    return from_dict(RigidConfig, data)


def _generate(config, start=0, tries=30):
    for seed in range(start, start + tries):
        try:
            return GENERATOR.generate(config, seed=seed, episode_id=f"r{seed}")
        except Rejected:
            continue
    raise AssertionError("every seed was rejected")


def _body(family="ellipsoid", z=1.0, **kw):
    shape = make_shape(family, 0.2, np.random.default_rng(0))
    args = dict(position=np.array([0.0, 0.0, z]), quat=np.array([1.0, 0, 0, 0]),
                velocity=np.zeros(3), angular_velocity=np.zeros(3), density=800.0,
                friction=0.8, damping_ratio=1.0)
    args.update(kw)
    return Body(shape, **args)


def test_free_fall_follows_gravity():
    fps = 50.0
    res = simulate([_body(z=3.0)], num_frames=20, fps=fps, timestep=0.001)
    z = res.poses[:, 0, 2, 3]
    t_contact = res.first_contact_time
    frames = [k for k in range(20) if (k + 1) / fps < t_contact]
    acc = np.diff(z[frames], 2) * fps**2
    np.testing.assert_allclose(acc, -9.81, atol=1e-6)
    assert np.isinf(t_contact) or t_contact > 0.3


@pytest.mark.parametrize("family", ["box", "cylinder", "hull", "compound"])
def test_objects_at_rest_do_not_sink(family):
    b = _body(family, z=0.3)
    res = simulate([b], num_frames=30, fps=10.0, timestep=0.001)
    P = res.poses[-1, 0]
    lowest = (b.shape.vertices @ P[:3, :3].T + P[:3, 3])[:, 2].min()
    assert lowest > -0.002, f"{family} sank {-lowest * 1000:.2f} mm"
    speed = np.linalg.norm(res.poses[-1, 0, :3, 3] - res.poses[-2, 0, :3, 3]) * 10
    assert speed < 0.01


def test_episode_is_valid_and_rigid():
    ep = _generate(small(num_objects_probs=[0, 0, 1]))
    assert check_episode(ep) == []
    assert ep.meta["generator"] == "rigid" and "mujoco" in ep.meta["versions"]
    objects = ep.meta["physics"]["objects"]
    assert sum(not o.get("static", False) for o in objects) == 3  # the kubric preset adds 0-2
    for k in np.unique(ep.point_instance):
        sel = np.nonzero(ep.point_instance == k)[0][:150]
        p = ep.tracks[:, sel].astype(np.float64)
        d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
        assert np.abs(d - d[0]).max() < 1e-3
    assert 1 <= ep.dims["Na"] <= 3


def test_same_seed_same_episode():
    cfg = small()
    a = _generate(cfg, start=3)
    b = GENERATOR.generate(cfg, seed=a.meta["seed"], episode_id=a.episode_id)
    assert a.equals(b)


@pytest.mark.parametrize("family", FAMILIES)
def test_every_family_builds_and_simulates(family):
    rng = np.random.default_rng(1)
    shape = make_shape(family, 0.25, rng)
    assert shape.faces.max() < len(shape.vertices) and shape.uv.shape == (len(shape.faces), 3, 2)
    assert 0.03 < shape.radius < 0.5
    res = simulate([_body(family, z=0.4)], num_frames=5, fps=10.0, timestep=0.001)
    assert res.finite and res.masses[0] > 0


def test_user_mesh_folder(tmp_path):
    import trimesh

    trimesh.creation.torus(major_radius=1.0, minor_radius=0.3).export(tmp_path / "torus.obj")
    trimesh.creation.box(extents=[1, 2, 3]).export(tmp_path / "brick.stl")
    shape = user_shape(tmp_path / "torus.obj", 0.3)
    assert abs(np.ptp(shape.vertices, axis=0).max() - 0.3) < 1e-6
    cfg = small(mesh_folder=str(tmp_path), mesh_probability=1.0, num_objects_probs=[1, 0, 0])
    ep = _generate(cfg)
    assert ep.meta["physics"]["objects"][0]["family"] in ("user:torus.obj", "user:brick.stl")
    assert check_episode(ep) == []
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValueError, match="no mesh files"):
        GENERATOR.generate(small(mesh_folder=str(empty)), seed=0, episode_id="x")


@pytest.mark.parametrize("override, message", [
    ("families=[\"torus\"]", "families must be a subset"),
    ("density=[100, 10]", "density: low 100.0 > high 10.0"),
    ("timestep_s=0.0007", "whole number of steps"),
    ("num_objects_probs=[0, 0, 0]", "num_objects_probs"),
])
def test_config_errors(override, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
        load_config(RigidConfig, overrides=[override])


def test_cli_generates_rigid_and_counts_rejections(tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "d"
    args = [sys.executable, "-m", "pz_dataset.cli", "generate", "rigid", "--out", str(out),
            "--num-episodes", "2", "--seed", "1", "--no-progress",
            "--set", "observer.camera.height=48", "--set", "observer.camera.width=48",
            "--set", "observer.gates.min_points=20", "--set", "observer.gates.min_flow_px=15"]
    r = subprocess.run(args, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert report["written"] == 2
    info = json.loads((out / "info.json").read_text())
    assert info["counts"] == {"rigid": {"drop": 2}}
    assert info["rejections"].get("rigid", {}) == report["rejections"]
    assert sum(report["rejections"].values()) > 0  # a 15 px motion gate rejects some drops


def test_the_sampled_world_is_frozen_and_its_bodies_are_released_apart():
    import dataclasses

    from generators.rigid.sampling import sample_world

    cfg = small(num_objects_probs=[0.0, 0.0, 1.0])
    world = sample_world(cfg, np.random.default_rng(3))
    assert len(world.bodies) == 3
    lo, hi = cfg.floor_friction
    assert lo <= world.floor_friction <= hi
    for i, a in enumerate(world.bodies):
        for b in world.bodies[i + 1:]:
            assert np.linalg.norm(a.position - b.position) > a.shape.radius + b.shape.radius
    with pytest.raises(dataclasses.FrozenInstanceError):
        world.bodies[0].density = 1.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        world.floor_friction = 0.0  # type: ignore[misc]


def test_the_physics_gates_reject_a_non_finite_or_too_deep_run():
    from generators.rigid.gates import check_simulation
    from generators.rigid.sim import SimResult

    cfg = small(max_penetration_m=0.01)
    poses = np.tile(np.eye(4), (2, 1, 1, 1))

    def run(pen: float, finite: bool = True) -> SimResult:
        return SimResult(poses, np.ones(1), pen, pen, 0.1, finite)

    check_simulation(cfg, run(0.01))
    with pytest.raises(Rejected) as err:
        check_simulation(cfg, run(0.0101))
    assert err.value.reason == "penetration" and "10.1 mm" in str(err.value)
    with pytest.raises(Rejected) as err:
        check_simulation(cfg, run(0.0, finite=False))
    assert err.value.reason == "nan"


def test_static_bodies_rest_on_the_floor_at_rest_and_are_placed_first():
    import dataclasses

    from generators.rigid.mjcf import build_mjcf
    from generators.rigid.sampling import sample_world

    cfg = small(num_objects_probs=[1.0, 0.0, 0.0], num_static_probs=[0.0, 0.0, 1.0],
                static_spawn_radius_m=1.0, spawn_radius_m=0.2, drop_height_m=[0.3, 0.4],
                size_m=[0.2, 0.3], families=["box", "cylinder", "hull"])
    world = sample_world(cfg, np.random.default_rng(5))
    assert [b.static for b in world.bodies] == [True, True, False]
    statics = world.bodies[:2]
    for b in statics:
        R = np.empty(9)
        import mujoco

        mujoco.mju_quat2Mat(R, b.quat)
        z = (b.shape.vertices @ R.reshape(3, 3).T)[:, 2] + b.position[2]
        assert abs(z.min()) < 1e-9  # on the floor
        assert np.all(b.velocity == 0) and np.all(b.angular_velocity == 0)
        assert np.all(np.abs(b.position[:2]) <= 1.0)
    a, b = statics
    assert np.linalg.norm(a.position[:2] - b.position[:2]) > a.shape.radius + b.shape.radius
    # no room for a second one: it is left out rather than placed overlapping
    crowded = small(num_objects_probs=[1.0, 0.0, 0.0], num_static_probs=[0.0, 0.0, 1.0],
                    static_spawn_radius_m=0.0)
    assert [b.static for b in sample_world(crowded, np.random.default_rng(5)).bodies] == \
        [True, False]
    xml = build_mjcf(world.bodies, timestep=cfg.timestep_s, floor_friction=0.5)
    assert xml.count("<freejoint/>") == 3  # free: a moving body can push them
    far = dataclasses.replace(world, bodies=(*statics, dataclasses.replace(
        world.bodies[2], position=np.array([30.0, 30.0, 1.0]))))  # nothing strikes them
    sim = simulate(far.bodies, num_frames=cfg.num_frames, fps=cfg.fps,
                   timestep=cfg.timestep_s, floor_friction=0.5)
    assert sim.finite
    for i in (0, 1):  # at rest in a stable pose: they stay (contact settles < 2 mm)
        assert np.abs(sim.poses[:, i, :3, 3] - sim.poses[0, i, :3, 3]).max() < 2e-3
        assert np.abs(sim.poses[:, i, :3, :3] - sim.poses[0, i, :3, :3]).max() < 1e-2
    assert np.linalg.norm(sim.poses[-1, 2, :3, 3] - sim.poses[0, 2, :3, 3]) > 0.05


def test_a_static_body_rests_on_a_face_in_a_stable_pose():
    from generators.rigid.sampling import resting_rotation

    box = make_shape("box", 0.3, np.random.default_rng(0))
    dims = np.ptp(box.vertices, axis=0)
    for seed in range(6):
        R = resting_rotation(box, np.random.default_rng(seed))
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1)
        v = box.vertices @ R.T
        height = np.ptp(v[:, 2])
        assert np.min(np.abs(dims - height)) < 1e-6  # one of the box's sides is vertical
        # a face lies on the floor: at least 4 corners at the lowest height
        assert np.sum(v[:, 2] - v[:, 2].min() < 1e-6) >= 4


def test_a_config_without_static_bodies_draws_the_same_world_as_before():
    from generators.rigid.sampling import sample_world

    base = small(preset="tabletop")
    same = small(preset="tabletop", num_static_probs=[1.0, 0.0, 0.0])
    a, b = (sample_world(c, np.random.default_rng(11)) for c in (base, same))
    assert len(a.bodies) == len(b.bodies)
    for x, y in zip(a.bodies, b.bodies, strict=True):
        assert np.array_equal(x.position, y.position) and not x.static
