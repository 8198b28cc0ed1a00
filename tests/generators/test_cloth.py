"""The cloth generator: Newton VBD/Style3D simulation, physics, grasps, gates, episodes
(small meshes)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("newton")

from generators.cloth import GENERATOR, ClothConfig  # noqa: E402
from generators.cloth.actions import boundary_loop, grasp_candidates  # noqa: E402
from generators.cloth.garments import GarmentConfig, make_garment  # noqa: E402
from generators.cloth.quality import edge_strain, mesh_edges, self_intersections  # noqa: E402
from generators.cloth.recording import record_worlds  # noqa: E402
from generators.cloth.sampling import sample_plan, sample_world  # noqa: E402
from generators.cloth.sim import ClothMaterial, ClothSim, SimSettings, WorldSpec  # noqa: E402
from generators.registry import Rejected  # noqa: E402
from pz_dataset.geometry import unproject  # noqa: E402
from pz_dataset.validate import check_episode  # noqa: E402


def small_config(**kw) -> ClothConfig:
    cfg = ClothConfig(num_frames=4, settle_s=0.25, prefold_probability=0.0, **kw)
    cfg.garment = GarmentConfig(target_vertices=120)
    return cfg


def _towel(n: int = 120):
    cfg = GarmentConfig(target_vertices=n, towel_width_m=(0.4, 0.4), towel_aspect=(1.5, 1.5))
    return make_garment("towel", cfg, np.random.default_rng(3))


def test_towel_corner_grasps_are_the_four_corners():
    g = _towel()
    corners = grasp_candidates(g.vertices, g.faces, "corner")
    assert len(corners) == 4
    lo, hi = g.vertices[:, :2].min(axis=0), g.vertices[:, :2].max(axis=0)
    for c in corners:  # each near a different bounding-box corner
        p = g.vertices[c, :2]
        assert min(abs(p[0] - lo[0]), abs(p[0] - hi[0])) < 0.05
        assert min(abs(p[1] - lo[1]), abs(p[1] - hi[1])) < 0.05
    assert set(boundary_loop(g.faces)) == set(g.boundary_vertices)
    shirt = make_garment("tshirt", GarmentConfig(target_vertices=300), np.random.default_rng(0))
    assert len(grasp_candidates(shirt.vertices, shirt.faces, "keypoint")) >= 6
    with pytest.raises(ValueError, match="grasp mode"):
        grasp_candidates(g.vertices, g.faces, "sleeve")


def test_target_vertices_sets_the_resolution():
    for kind in ("towel", "tshirt", "shorts"):
        g = make_garment(kind, GarmentConfig(target_vertices=1000), np.random.default_rng(1))
        assert 800 <= len(g.vertices) <= 1250, (kind, len(g.vertices))


def test_self_intersections_counts_crossings():
    g = _towel()
    assert self_intersections(g.vertices, g.faces) == 0
    # a second copy rotated to stand upright through the first one
    v2 = g.vertices[:, [0, 2, 1]].copy()
    both_v = np.concatenate([g.vertices, v2])
    both_f = np.concatenate([g.faces, g.faces + len(g.vertices)])
    assert self_intersections(both_v, both_f) > 5


@pytest.mark.parametrize("solver", ["style3d", "vbd"])
def test_cloth_at_rest_does_not_penetrate_the_table(solver):
    g = _towel()
    v0 = g.vertices.copy()
    v0[:, 2] += 0.03
    sim = ClothSim([WorldSpec(v0, g.vertices, g.faces)], SimSettings(solver=solver))
    for _ in range(int(0.5 / sim.settings.substep_s)):
        sim.step()
    q = sim.positions()
    assert np.isfinite(q).all()
    assert q[:, 2].min() > 0.0  # particles rest one radius above the plane
    assert q[:, 2].max() < 0.01  # and lie flat
    assert np.linalg.norm(sim.velocities(), axis=1).max() < 0.05
    edges = mesh_edges(g.faces)
    rest = np.linalg.norm(g.vertices[edges[:, 0]] - g.vertices[edges[:, 1]], axis=1)
    assert np.abs(edge_strain(q, edges, rest)).max() < 0.05


def _fall(material: ClothMaterial, seconds: float, **settings) -> ClothSim:
    g = _towel()
    v0 = g.vertices.copy()
    v0[:, 2] += 2.0
    sim = ClothSim([WorldSpec(v0, g.vertices, g.faces, material)], SimSettings(**settings))
    for _ in range(int(round(seconds / sim.settings.substep_s))):
        sim.step()
    return sim


def test_free_fall_reaches_g_t_without_drag():
    t = 0.3
    sim = _fall(ClothMaterial(drag=0.0, damping=0.0), t)
    vz = sim.velocities()[:, 2]
    assert abs(vz.mean() / (-9.81 * t) - 1.0) < 0.02
    # a rigid translation: every particle falls alike, and internal damping does not
    # slow it (it only damps motion relative to the neighbours)
    assert vz.std() < 0.01 * abs(vz.mean())
    damped = _fall(ClothMaterial(drag=0.0, damping=30.0), t).velocities()[:, 2]
    assert abs(damped.mean() / (-9.81 * t) - 1.0) < 0.02
    # Style3D: with the velocity recomputed from the positions it reaches g t too; its own
    # velocity (scaled by 0.998 every substep) falls short, the deficit that setting removes
    s3d = dict(solver="style3d", substep_s=1.0 / 240.0)
    exact = _fall(ClothMaterial(drag=0.0, damping=0.0), t, **s3d)
    assert abs(exact.velocities()[:, 2].mean() / (-9.81 * t) - 1.0) < 0.02
    raw = _fall(ClothMaterial(drag=0.0, damping=0.0), t, exact_velocity=False, **s3d)
    assert raw.velocities()[:, 2].mean() / (-9.81 * t) < 0.95


def test_vbd_self_contact_caps_the_speed_per_substep():
    """VBD's penetration-free truncation moves a particle at most 0.5 x relaxation x
    (margin + gap) per substep: with the former 2 mm gap at 1/240 s a free fall stalls
    near 0.6 m/s; the default's wider gap and finer substep lift the cap above g t."""
    t = 0.3
    narrow = SimSettings(substep_s=1.0 / 240.0, self_contact_gap_m=0.002)
    cap = narrow.vbd_speed_cap_mps()
    assert 0.55 < cap < 0.65
    vz = _fall(ClothMaterial(drag=0.0, damping=0.0), t, substep_s=1.0 / 240.0,
               self_contact_gap_m=0.002).velocities()[:, 2]
    assert abs(-vz.mean() / cap - 1.0) < 0.03
    assert SimSettings().vbd_speed_cap_mps() > 4.0


def test_a_leaning_towel_collapses_faster_than_a_rigid_plank():
    """A 0.4 m towel standing on the table, tilted 10 degrees, is limp: its top comes down
    faster than a rigid plank pivoting about its foot would (the default solver with
    self-contact; tools/perf/cloth_collapse.py measures the times)."""
    from tools.perf.cloth_collapse import plank_times, standing_towel

    g, v = standing_towel(120)
    s = SimSettings()
    v[:, 2] += s.particle_radius_m + 5e-4
    top = np.argsort(-v[:, 2])[:5]
    sim = ClothSim([WorldSpec(v, g.vertices, g.faces, ClothMaterial(drag=0.0))], s)
    h0 = v[top, 2].mean() - s.particle_radius_m
    plank_half = plank_times(h0, 10.0, (0.5,))[0]
    for _ in range(int(round(plank_half / s.substep_s))):
        sim.step()
    h = sim.positions()[top, 2].mean() - s.particle_radius_m
    assert h < 0.3 * h0  # well past half height when the plank reaches it


def test_air_drag_slows_a_flat_fall_monotonically():
    t = 0.3
    speeds = [-_fall(ClothMaterial(drag=d, damping=0.0), t).velocities()[:, 2].mean()
              for d in (0.0, 0.3, 1.0, 3.0)]
    assert all(a > b for a, b in zip(speeds, speeds[1:], strict=False)), speeds
    # quadratic drag: the terminal speed of a flat sheet is sqrt(rho_A g / drag)
    # (0.2 kg/m^2, drag 3: 0.81 m/s), approached from below
    terminal = np.sqrt(0.2 * 9.81 / 3.0)
    assert 0.8 * terminal < speeds[-1] < 1.02 * terminal


def test_air_drag_acts_on_the_normal_velocity_only():
    """A sheet moving in its own plane meets no pressure drag; one moving along its
    normal does."""
    g = _towel()
    v0 = g.vertices.copy()
    v0[:, 2] += 2.0
    out = []
    for vel in ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)):
        sim = ClothSim([WorldSpec(v0, g.vertices, g.faces, ClothMaterial(drag=1.0, damping=0.0))],
                       SimSettings())
        sim.state0.particle_qd.assign(np.tile(np.asarray(vel, np.float32), (len(v0), 1)))
        for _ in range(int(round(0.1 / sim.settings.substep_s))):
            sim.step()
        out.append(sim.velocities().mean(axis=0))
    assert abs(out[0][0] - 1.0) < 1e-3  # in-plane: undamped
    assert out[1][2] < 1.0 - 9.81 * 0.1 - 0.02  # along the normal: gravity and drag


@pytest.mark.parametrize("solver", ["style3d", "vbd"])
def test_grasped_particles_follow_the_commanded_path_and_strain_is_bounded(solver):
    cfg = small_config(actions=("lift",), two_grasp_probability=1.0,
                       sim=SimSettings(solver=solver))
    cfg.num_frames = 10  # the default speed of the motion
    w = sample_world(cfg, np.random.default_rng(5))
    rec = record_worlds(cfg, [w])[0][0]
    frames = rec.frames
    plan = rec.plan
    times = np.arange(cfg.num_frames) / cfg.fps
    commanded = plan.grasp_points(times)
    assert len(plan.grasp_vertices) == 2
    np.testing.assert_allclose(frames[:, plan.grasp_vertices], commanded, atol=1e-5)
    assert rec.grasp_error < 1e-5
    lift = plan.params["lift_offset"][2]
    assert frames[-1, plan.grasp_vertices, 2].min() > frames[0, plan.grasp_vertices, 2].max() \
        + 0.5 * lift
    g = w.garment
    edges = mesh_edges(g.faces)
    rest = np.linalg.norm(g.vertices[edges[:, 0]] - g.vertices[edges[:, 1]], axis=1)
    strain = np.abs(edge_strain(frames, edges, rest))
    # VBD converges more slowly on a sheet hanging from two patches (docs/generators.md)
    assert np.percentile(strain, 99, axis=1).max() < (0.1 if solver == "style3d" else 0.3)


@pytest.fixture(scope="module")
def episode():
    cfg = small_config()
    for seed in range(10):
        try:
            return cfg, seed, GENERATOR.generate(cfg, seed=seed, episode_id=f"cloth-{seed}")
        except Rejected:
            continue
    pytest.fail("ten seeds in a row were rejected")


def test_episode_is_valid_and_conditioned_on_the_actuator(episode):
    cfg, _, ep = episode
    assert check_episode(ep) == []
    meta = ep.meta
    assert meta["category"] == "deformable"
    assert meta["subtype"] in ("towel", "tshirt", "shorts")
    T = cfg.num_frames
    act = ep.actuators
    assert act.shape[0] == T and act.shape[2] == 8 and act.shape[1] >= 1
    assert (ep.cond_idx == -1).all()
    assert ep.cond_tracks.shape == (T, act.shape[1], 3)
    # frame-0 tracks are the unprojected depth of their pixels
    uv = ep.track_uv
    d = ep.depth[0][uv[:, 1].astype(int), uv[:, 0].astype(int)]
    p0 = unproject(uv, d, ep.K, ep.cam_to_world[0])
    assert np.abs(p0 - ep.tracks[0]).max() < 1e-3
    q = meta["physics"]["quality"]
    assert q["below_table_m"] <= cfg.max_below_table_m
    assert q["strain_p99"] <= cfg.max_strain


def test_same_seed_same_episode(episode):
    cfg, seed, ep = episode
    again = GENERATOR.generate(cfg, seed=seed, episode_id=f"cloth-{seed}")
    for name in ("tracks", "rgb", "depth", "cond_tracks", "actuators"):
        np.testing.assert_array_equal(getattr(again, name), getattr(ep, name), err_msg=name)


def test_quasi_static_mode_stores_equilibria_and_is_deterministic():
    out = {}
    for mode in ("dynamic", "quasi_static"):
        cfg = small_config(actions=("lift",), action_mode=mode)
        cfg.num_frames = 6
        runs = []
        for _ in range(2):
            w = sample_world(cfg, np.random.default_rng(21))
            runs.append((w, record_worlds(cfg, [w])[0][0]))
        np.testing.assert_array_equal(runs[0][1].frames, runs[1][1].frames)
        out[mode] = runs[0]
    (dyn_world, dyn), (qs_world, qs) = out["dynamic"], out["quasi_static"]
    assert qs_world.physics["action_mode"] == "quasi_static"
    # the same scene and the same commanded grasp path, frame for frame
    np.testing.assert_array_equal(dyn_world.initial, qs_world.initial)
    times = np.arange(6) / 10.0
    for rec in (dyn, qs):
        np.testing.assert_allclose(rec.frames[:, rec.plan.grasp_vertices],
                                   rec.plan.grasp_points(times), atol=1e-5)
    # the stored quasi-static frames are much nearer rest than the dynamic ones (not
    # fully: the settle budget ends first, docs/generators.md)
    assert qs.max_speed < 0.5 * dyn.max_speed


def test_two_worlds_in_one_model_match_single_worlds():
    cfg = small_config(actions=("fold", "push"))
    seeds = [11, 12]
    singles = []
    for s in seeds:
        w = sample_world(cfg, np.random.default_rng(s))
        singles.append(record_worlds(cfg, [w])[0][0].frames)

    def batched():
        worlds = [sample_world(cfg, np.random.default_rng(s)) for s in seeds]
        return list(zip(worlds, record_worlds(cfg, worlds)[0], strict=True))

    runs = batched()
    times = np.arange(cfg.num_frames) / cfg.fps
    # each world is coloured alone and VBD's worlds share one place, so the first world
    # is its single run bit for bit
    np.testing.assert_array_equal(runs[0][1].frames, singles[0])
    for (w, rec), (_, again), single in zip(runs, batched(), singles, strict=True):
        frames = rec.frames
        # a batched run is reproducible
        np.testing.assert_array_equal(frames, again.frames)
        # worlds do not interact; a later world is its single run up to float32 rounding
        # (something shared by all worlds, most likely the order in which the one
        # self-contact BVH finds a world's contacts, still changes it; docs/generators.md)
        assert np.abs(frames - single).max() < 1e-4
        if rec.plan.kind != "push":
            np.testing.assert_allclose(frames[:, rec.plan.grasp_vertices],
                                       rec.plan.grasp_points(times), atol=1e-5)
        g = w.garment
        edges = mesh_edges(g.faces)
        rest = np.linalg.norm(g.vertices[edges[:, 0]] - g.vertices[edges[:, 1]], axis=1)
        assert np.percentile(np.abs(edge_strain(frames, edges, rest)), 99) < cfg.max_strain


def test_sampled_worlds_and_plans_are_frozen_and_a_push_has_a_pusher():
    cfg = small_config(actions=("push",))
    w = sample_world(cfg, np.random.default_rng(0))
    assert w.action == "push" and w.pusher_radius_m > 0 and w.pusher_half_length_m > 0
    push = sample_plan(cfg, w, w.initial, "push", 1.0)
    p = push.pusher
    assert (p.radius_m, p.half_length_m) == (w.pusher_radius_m, w.pusher_half_length_m)
    assert abs(np.linalg.norm(p.direction) - 1.0) < 1e-12 and p.direction[2] == 0.0
    # the front point (the conditioning track) slides distance_m along the direction
    np.testing.assert_allclose(push.grasp_points(0.0)[0], p.start + p.direction * p.radius_m)
    np.testing.assert_allclose(push.grasp_points(1.0)[0],
                               p.start + p.direction * (p.distance_m + p.radius_m))
    # the capsule starts behind every cloth point along the push
    assert ((w.initial - p.start) @ p.direction).min() > p.radius_m
    # a grasp plan's held particles start where they are in the positions it is drawn from
    lift = sample_plan(cfg, w, w.initial, "lift", 1.0)
    assert lift.pusher is None and len(lift.held) == len(lift.held_start) >= 1
    for held, start in zip(lift.held, lift.held_start, strict=True):
        np.testing.assert_array_equal(start, w.initial[held])
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.action = "fold"
    with pytest.raises(dataclasses.FrozenInstanceError):
        lift.held_start = ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.material.shear = 1.0


def test_a_batch_model_holds_each_world_as_it_is_alone():
    """Each world is built in a builder of its own and merged in (build_model): world k
    of a batch has the particles, triangles, hinges and pusher of the 1-world model of
    its spec, at its offset, and each pusher is a body of its own world."""
    from generators.cloth.sim import build_model

    cfg = small_config(actions=("push", "lift"))
    specs = []
    for seed in range(4):
        w = sample_world(cfg, np.random.default_rng(seed))
        specs.append(WorldSpec(w.initial, w.garment.vertices, w.garment.faces, w.material,
                               pusher_radius_m=w.pusher_radius_m,
                               pusher_half_length_m=w.pusher_half_length_m))
    assert {s.pusher_radius_m > 0 for s in specs} == {True, False}  # both kinds in it
    batch = build_model(specs, cfg.sim, "cpu")
    m = batch.model
    body_world = m.body_world.numpy()
    tri, edge = m.tri_indices.numpy(), m.edge_indices.numpy()
    for k, spec in enumerate(specs):
        alone = build_model([spec], cfg.sim, "cpu")
        a, off, n = alone.model, batch.offsets[k], batch.counts[k]
        assert n == a.particle_count
        for name in ("particle_q", "particle_mass", "particle_radius"):
            np.testing.assert_array_equal(getattr(m, name).numpy()[off:off + n],
                                          getattr(a, name).numpy(), err_msg=name)
        mine = tri[(tri[:, 0] >= off) & (tri[:, 0] < off + n)] - off
        np.testing.assert_array_equal(mine, a.tri_indices.numpy())
        hinges = edge[(edge[:, 2] >= off) & (edge[:, 2] < off + n)]
        hinges = np.where(hinges >= 0, hinges - off, hinges)
        np.testing.assert_array_equal(hinges, a.edge_indices.numpy())
        if spec.pusher_radius_m > 0:
            assert batch.pusher_bodies[k] >= 0 and body_world[batch.pusher_bodies[k]] == k
        else:
            assert batch.pusher_bodies[k] == -1
    assert len(set(b for b in batch.pusher_bodies if b >= 0)) == sum(
        s.pusher_radius_m > 0 for s in specs)


def test_a_prefold_goes_into_the_recording_not_the_world():
    cfg = small_config(actions=("lift",))
    cfg.num_frames, cfg.prefold_probability = 2, 1.0
    w = sample_world(cfg, np.random.default_rng(4))
    physics = dict(w.physics)
    rec = record_worlds(cfg, [w])[0][0]
    assert rec.prefold is not None and rec.prefold.kind == "fold"
    assert rec.plan.kind == "lift" and rec.frames.shape == (2, len(w.initial), 3)
    assert w.physics == physics and "prefold" not in w.physics


def test_config_errors_are_clear():
    with pytest.raises(ValueError, match="subtypes"):
        small_config(subtypes=("hat",)).validate()
    with pytest.raises(ValueError, match="whole number"):
        small_config(fps=7.0).validate()
    with pytest.raises(ValueError, match="solver must be"):
        small_config(sim=SimSettings(solver="flex")).validate()
    with pytest.raises(ValueError, match="substep_s"):
        small_config(sim=SimSettings(substep_s=0.5)).validate()
    with pytest.raises(ValueError, match="action_mode"):
        small_config(action_mode="static").validate()
    with pytest.raises(ValueError, match="linear_iterations"):
        small_config(sim=SimSettings(linear_iterations=0)).validate()
    with pytest.raises(ValueError, match="vbd_bound_relaxation"):
        small_config(sim=SimSettings(vbd_bound_relaxation=1.0)).validate()
    with pytest.raises(ValueError, match="vbd_contact_buffer"):
        small_config(sim=SimSettings(vbd_contact_buffer=0)).validate()
    with pytest.raises(ValueError, match="ClothSim needs"):
        ClothSim([])
    bad = dataclasses.replace(small_config(), density=(0.0, 0.1))
    with pytest.raises(ValueError, match="density"):
        bad.validate()


def test_cli_subtype_and_batched_worlds(tmp_path):
    from pz_dataset.cli import main as pz
    from pz_dataset.io.reader import open_dataset

    out = tmp_path / "cloth"
    args = ["generate", "cloth", "--out", str(out), "--num-episodes", "2", "--no-progress",
            "--subtype", "towel", "--set", "num_frames=4", "--set", "settle_s=0.25",
            "--set", "prefold_probability=0", "--set", "garment.target_vertices=100",
            "--set", "worlds=2"]
    assert pz(args) == 0
    ds = open_dataset(str(out))
    assert len(ds) == 2
    assert {ds[i].meta["subtype"] for i in range(2)} == {"towel"}
    assert pz(["generate", "cloth", "--out", str(out), "--subtype", "hat"]) == 2
