"""The cloth worlds' command tables: every substep's commanded kinematic state of all
worlds at once (generators/cloth/recording.py), loaded once and written by
``ClothSim.step`` from the device copy."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("newton")

from generators.cloth import ClothConfig  # noqa: E402
from generators.cloth.garments import GarmentConfig  # noqa: E402
from generators.cloth.recording import (  # noqa: E402
    COMMAND_CHUNK,
    PhaseTimes,
    command_table,
    held_runs,
    record_worlds,
    run_phase,
)
from generators.cloth.sampling import sample_plan, sample_world  # noqa: E402
from generators.cloth.sim import ClothSim, CommandTable, SimSettings, WorldSpec  # noqa: E402
from pz_dataset.config import ConfigError, from_dict, to_dict  # noqa: E402

DT = 1.0 / 480.0


def _config(**kw) -> ClothConfig:
    cfg = ClothConfig(num_frames=4, settle_s=0.25, prefold_probability=0.0, **kw)
    cfg.garment = GarmentConfig(target_vertices=120)
    return cfg


def _plans():
    """A drop (released mid-way), a push, no plan, a two-grasp fold and a lift, on the
    worlds' initial positions, with their particle offsets."""
    cfg = _config(two_grasp_probability=1.0)
    plans, offsets, off = [], [], 0
    for seed, action in enumerate(("drop", "push", None, "fold", "lift")):
        w = sample_world(cfg, np.random.default_rng(seed))
        offsets.append(off)
        off += len(w.initial)
        plans.append(None if action is None else
                     sample_plan(cfg, w, w.initial, action, duration=0.2))
    assert plans[0].release_s < 0.3 and len(plans[3].grasp_vertices) == 2
    return offsets, plans


def commanded(offsets: list[int], plans: list, t: float, hold: bool):
    """The held particles' commanded state at one time ``t`` (global ids, positions,
    velocities; None when nothing is held) and the pushers' poses [(world, center,
    quaternion xyzw, velocity)], one plan method call per world: the definition
    ``command_table`` is vectorized from: the per-substep loop over worlds the generator ran
    before, kept here as the tables' oracle."""
    ids, pos, vel, pushers = [], [], [], []
    for w_i, plan in enumerate(plans):
        if plan is None:
            continue
        off = offsets[w_i]
        if plan.kind == "push":
            p, quat, v = plan.pusher_pose(t)
            pushers.append((w_i, p, quat, 0.0 * v if hold else v))
        elif plan.held_now(t):
            gp = plan.grasp_points(t)
            gv = 0.0 * plan.grasp_points(t) if hold else plan.grasp_velocities(t)
            for g_i, held in enumerate(plan.held):
                shift = gp[g_i] - plan.start[g_i]
                ids.append(held + off)
                pos.append(plan.held_start[g_i] + shift)
                vel.append(np.tile(gv[g_i], (len(held), 1)))
    if not ids:
        return None, pushers
    return (np.concatenate(ids), np.concatenate(pos), np.concatenate(vel)), pushers


def _same(a, b) -> bool:
    """The same float64 numbers, bit for bit (signed zeros included)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("hold", [False, True])
def test_the_table_holds_the_per_substep_commanded_values_exactly(hold):
    offsets, plans = _plans()
    steps = 170  # past the drop's release and every motion's end
    t = np.full(steps, 0.125) if hold else 0.0 + np.arange(1, steps + 1) * DT
    runs = held_runs(plans, t)
    if hold:
        assert runs == [(0, steps)]
    else:
        # the drop's release splits the phase; nothing else changes the held set
        release = int(np.searchsorted(t, plans[0].release_s))
        assert runs == [(0, release), (release, steps)]
    rows = 0
    for a, b in runs:
        table = command_table(offsets, plans, t[a:b], hold)
        assert table.steps == b - a
        for r in range(table.steps):
            kin, pushers = commanded(offsets, plans, float(t[a + r]), hold)
            assert _same(table.held, kin[0])
            assert _same(table.held_q[r], kin[1]) and _same(table.held_qd[r], kin[2])
            assert [w for w, *_ in pushers] == table.pusher_worlds.tolist() == [1]
            _, p, quat, v = pushers[0]
            assert _same(table.pusher_q[r, 0], p) and _same(table.pusher_qd[r, 0], v)
            assert _same(table.pusher_quat[0], quat)
            rows += 1
    assert rows == steps


def test_a_table_across_a_release_is_refused_and_free_phases_have_empty_tables():
    offsets, plans = _plans()
    t = np.arange(1, 171) * DT
    with pytest.raises(ValueError, match="held_runs"):
        command_table(offsets, plans, t, hold=False)
    free = command_table(offsets, [None] * len(plans), t, hold=False)
    assert free.steps == len(t) and free.held.size == 0 and free.pusher_worlds.size == 0
    assert held_runs([None] * len(plans), t) == [(0, len(t))]


def _sim(**settings) -> tuple[ClothSim, ClothConfig]:
    cfg = _config(actions=("push",))
    w = sample_world(cfg, np.random.default_rng(0))
    spec = WorldSpec(w.initial, w.garment.vertices, w.garment.faces, w.material,
                     pusher_radius_m=w.pusher_radius_m,
                     pusher_half_length_m=w.pusher_half_length_m)
    return ClothSim([spec, spec], SimSettings(**settings)), cfg


def test_step_writes_the_loaded_rows_and_refuses_to_run_past_them():
    sim, _ = _sim()
    n = sim.counts[0]
    held = np.array([3, n + 5])  # one particle in each world
    steps = 3
    q = np.stack([np.array([[0.1, 0.2, 0.3 + k], [-0.1, 0.0, 0.5 + k]]) for k in range(steps)])
    table = dataclasses.replace(
        CommandTable.free(steps), held=held, held_q=q, held_qd=np.zeros_like(q),
        pusher_worlds=np.array([1]), pusher_q=np.tile([0.0, 0.3, 0.05], (steps, 1, 1)),
        pusher_quat=np.array([[0.0, 0.0, 0.0, 1.0]]),
        pusher_qd=np.tile([0.0, 0.2, 0.0], (steps, 1, 1)))
    sim.command(table)
    assert not sim.free_mask()[held].any() and sim.free_mask().sum() == sum(sim.counts) - 2
    assert (sim.model.particle_mass.numpy()[held] == 0).all()
    for k in range(steps):
        sim.step()
        # held particles stay exactly where their row put them (float32 of the float64)
        got = sim.state0.particle_q.numpy()[held]
        want = (q[k] + sim.shift[[0, 1]]).astype(np.float32)
        np.testing.assert_array_equal(got, want)
    body = sim.pusher_bodies[1]
    pose = sim.state0.body_q.numpy()[body]
    np.testing.assert_array_equal(pose[:3], np.float32([0.0 + sim.shift[1, 0], 0.3, 0.05]))
    np.testing.assert_array_equal(sim.state0.body_qd.numpy()[body][:3], np.float32([0, 0.2, 0]))
    # world 0's pusher was not commanded: still parked under the table
    assert sim.state0.body_q.numpy()[sim.pusher_bodies[0]][2] == np.float32(-10.0)
    with pytest.raises(RuntimeError, match="load the next one"):
        sim.step()
    # releasing restores the masses
    sim.command(CommandTable.free(1))
    assert sim.free_mask().all()
    np.testing.assert_array_equal(sim.model.particle_mass.numpy(), sim.mass)


def test_long_phases_are_loaded_in_chunks_with_the_same_result(monkeypatch):
    import generators.cloth.recording as recording

    cfg = _config(actions=("lift",))

    def run(chunk):
        monkeypatch.setattr(recording, "COMMAND_CHUNK", chunk)
        w = sample_world(cfg, np.random.default_rng(4))
        spec = WorldSpec(w.initial, w.garment.vertices, w.garment.faces, w.material)
        sim = ClothSim([spec], SimSettings())
        plan = sample_plan(cfg, w, w.initial, "lift", duration=0.05)
        times = PhaseTimes()
        rec = run_phase(sim, [plan], 30, record_every=10, times=times)
        assert times.substeps == 30 and min(times.command_s, times.launch_s) > 0
        return np.stack(rec.frames[0])

    assert COMMAND_CHUNK >= 30
    np.testing.assert_array_equal(run(7), run(COMMAND_CHUNK))


def test_record_worlds_reports_the_parts_of_its_time():
    cfg = _config(actions=("push",))
    cfg.settle_s = 0.02
    w = sample_world(cfg, np.random.default_rng(0))
    times = PhaseTimes()
    _, timings = record_worlds(cfg, [w], times=times)
    assert set(timings) == {"settle_s", "action_s", "sim_build_s", "sim_command_s",
                            "sim_launch_s", "sim_sync_s"}
    parts = (timings["sim_build_s"] + timings["sim_command_s"] + timings["sim_launch_s"]
             + timings["sim_sync_s"])
    assert 0 < parts <= timings["settle_s"] + timings["action_s"]
    assert 0 < timings["sim_build_s"] == times.build_s < timings["settle_s"]


def test_graph_capture_replays_the_same_substeps_bit_for_bit():
    """Warp captures on the CPU device too, so the replayed graphs (one per input state
    and settle rate) are checked against the launches here."""
    cfg = _config(actions=("push",))
    out = []
    for capture in (False, True):
        sim, _ = _sim(graph_capture=capture)
        w = sample_world(cfg, np.random.default_rng(0))
        plan = sample_plan(cfg, w, w.initial, "push", duration=0.05)
        rec = run_phase(sim, [plan, None], 30, record_every=10)
        held = run_phase(sim, [plan, None], 6, t0=0.05, hold=True, record_every=3,
                         settle_rate=5.0)
        assert len(sim._graphs) == (4 if capture else 0)
        out.append(np.concatenate([np.stack(rec.frames[0] + held.frames[0]),
                                   np.stack(rec.frames[1] + held.frames[1])]))
    assert np.abs(out[0][-1] - out[0][0]).max() > 0.01  # the push moved the cloth
    np.testing.assert_array_equal(out[1], out[0])


def test_graph_capture_needs_vbd_and_is_left_out_of_the_config_when_off():
    with pytest.raises(ValueError, match="needs solver vbd"):
        SimSettings(graph_capture=True, solver="style3d").validate()
    cfg = ClothConfig()
    assert "graph_capture" not in to_dict(cfg)["sim"]  # earlier episodes' config unchanged
    on = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, graph_capture=True))
    assert to_dict(on)["sim"]["graph_capture"] is True
    assert from_dict(ClothConfig, to_dict(on)).sim.graph_capture is True
    with pytest.raises(ConfigError, match="needs solver vbd"):
        from_dict(ClothConfig, {"sim": {"graph_capture": True, "solver": "style3d"}})


def test_self_contact_detection_once_a_substep_halves_the_detections():
    counts = {}
    for mode in ("pre_post_init", "pre_init"):
        sim, _ = _sim(self_contact_detection=mode)
        detect = sim.pipeline._detect_soft_self_contact
        calls = []

        def counted(*a, _detect=detect, _calls=calls, **k):
            _calls.append(1)
            return _detect(*a, **k)

        sim.pipeline._detect_soft_self_contact = counted
        run_phase(sim, [None, None], 4)
        counts[mode] = len(calls)
    assert counts == {"pre_post_init": 8, "pre_init": 4}


def test_self_contact_detection_is_checked_and_left_out_of_the_config_at_its_default():
    with pytest.raises(ValueError, match="self_contact_detection must be"):
        SimSettings(self_contact_detection="always").validate()
    with pytest.raises(ValueError, match="vbd only"):
        SimSettings(self_contact_detection="pre_init", solver="style3d").validate()
    cfg = ClothConfig()
    assert "self_contact_detection" not in to_dict(cfg)["sim"]
    on = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim,
                                                          self_contact_detection="pre_init"))
    assert from_dict(ClothConfig, to_dict(on)).sim.self_contact_detection == "pre_init"


def test_vbd_worlds_share_one_place_and_style3d_worlds_are_spread():
    assert SimSettings().spacing_m() == 0.0
    assert SimSettings(solver="style3d").spacing_m() == 5.0
    assert SimSettings(world_spacing_m=2.5).spacing_m() == 2.5
    with pytest.raises(ValueError, match="world_spacing_m must be"):
        SimSettings(solver="style3d", world_spacing_m=0.0).validate()
    with pytest.raises(ValueError, match="world_spacing_m must be"):
        SimSettings(world_spacing_m=-1.0).validate()
    sim, _ = _sim()  # two VBD worlds
    assert not sim.shift.any()
    np.testing.assert_array_equal(sim.world_positions(0), sim.world_positions(1))


def test_prefold_s_sets_the_prefold_and_stays_out_of_the_default_meta():
    """The pre-fold's duration is the config's ``prefold_s``; at its default (0.6 s) the
    key is left out of an episode's meta (so adding it changed no episode)."""
    import dataclasses

    import numpy as np

    from generators.cloth import ClothConfig
    from generators.cloth.sampling import maybe_prefold, sample_world
    from pz_dataset.config import default_config, load_config, to_dict

    base = default_config(ClothConfig)
    assert base.prefold_s == 0.6 and "prefold_s" not in to_dict(base)
    slow = load_config(ClothConfig, overrides=["prefold_s=1.2", "prefold_probability=1.0"])
    assert to_dict(slow)["prefold_s"] == 1.2
    world = sample_world(slow, np.random.default_rng(4))
    plan = maybe_prefold(slow, world, world.initial)
    assert plan is not None and plan.kind == "fold" and plan.duration_s == 1.2
    fast = dataclasses.replace(slow, prefold_s=0.6)
    again = maybe_prefold(fast, sample_world(fast, np.random.default_rng(4)), world.initial)
    assert again.duration_s == 0.6  # the same draws, another duration
    assert np.array_equal(again.grasp_vertices, plan.grasp_vertices)
