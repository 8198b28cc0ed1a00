"""The cloth generator's static_equilibrium action mode with the VBD relaxation solve
(``equilibrium_solver = "vbd"``, generators/cloth/equilibrium.py): per-frame residuals,
the held particles on their path, still grippers leave the cloth where it was,
determinism, the equilibrium gate (small meshes, few frames). The global solve's tests
are in test_cloth_statics.py."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("newton")

from generators.cloth import ClothConfig  # noqa: E402
from generators.cloth.equilibrium import GRAVITY  # noqa: E402
from generators.cloth.generator import simulated  # noqa: E402
from generators.cloth.quality import check_gates  # noqa: E402
from generators.cloth.recording import record_worlds  # noqa: E402
from generators.cloth.sampling import sample_world  # noqa: E402
from pz_dataset.errors import Rejected  # noqa: E402
from tests.factories import lifted_towel_config  # noqa: E402


def eq_config(**kw) -> ClothConfig:
    """A towel on a grippy table (friction 1) lifted a little by one gripper, the motion
    over by frame 2 of 5."""
    return lifted_towel_config(target_vertices=120, **{
        "num_frames": 5, "equilibrium_solver": "vbd", "action_fraction": (0.5, 0.5),
        "lift_height_m": (0.06, 0.06), **kw})


@pytest.fixture(scope="module")
def lifted():
    cfg = eq_config()
    w = sample_world(cfg, np.random.default_rng(5))
    return cfg, w, record_worlds(cfg, [w])[0][0]


def test_every_frame_reports_a_residual_within_the_tolerance(lifted):
    cfg, _, rec = lifted
    assert len(rec.equilibrium) == cfg.num_frames
    for e in rec.equilibrium:
        assert e.converged and 0.0 <= e.residual_p99 <= e.residual_max
        assert e.residual_max <= cfg.equilibrium_tolerance
        assert 1 <= e.steps <= cfg.equilibrium_max_steps
    # the cloth hangs: the lift raised more than the held patch
    z = rec.frames[-1][:, 2]
    assert (z > 0.02).sum() > 3 * len(rec.plan.held[0])


def test_held_particles_sit_at_the_commanded_positions(lifted):
    cfg, w, rec = lifted
    plan = rec.plan
    times = np.arange(cfg.num_frames) / cfg.fps
    np.testing.assert_allclose(rec.frames[:, plan.grasp_vertices], plan.grasp_points(times),
                               atol=1e-5)
    assert rec.grasp_error <= 1e-5
    assert check_gates(cfg, w.garment, rec)["grasp_error_m"] <= cfg.max_grasp_error_m


def test_a_frame_with_still_grippers_stays_at_the_previous_equilibrium(lifted):
    cfg, _, rec = lifted
    assert rec.plan.duration_s <= 2 / cfg.fps  # frames 2, 3 and 4 have the same constraints
    step_m = cfg.equilibrium_tolerance * GRAVITY * cfg.equilibrium_step_s ** 2
    for k in (3, 4):
        moved = np.linalg.norm(rec.frames[k] - rec.frames[k - 1], axis=1).max()
        # the previous frame is already at equilibrium: the next solve stops at once or
        # after a few steps within the tolerance
        assert rec.equilibrium[k].steps <= 5, rec.equilibrium[k]
        assert moved <= rec.equilibrium[k].steps * step_m + 1e-6, moved


def test_same_seed_same_equilibria():
    cfg = eq_config(num_frames=3)
    runs = [record_worlds(cfg, [sample_world(cfg, np.random.default_rng(9))])[0][0]
            for _ in range(2)]
    np.testing.assert_array_equal(runs[0].frames, runs[1].frames)
    assert runs[0].equilibrium == runs[1].equilibrium


def test_an_unconverged_frame_is_rejected_with_its_reason():
    cfg = eq_config(num_frames=3, equilibrium_max_steps=1)
    w = sample_world(cfg, np.random.default_rng(5))
    rec = record_worlds(cfg, [w])[0][0]
    assert not all(e.converged for e in rec.equilibrium)
    with pytest.raises(Rejected, match="not at equilibrium") as err:
        simulated(cfg, w, rec, {})
    assert err.value.reason == "equilibrium"


def test_meta_carries_the_per_frame_residuals(lifted):
    cfg, w, rec = lifted
    physics = simulated(cfg, w, rec, {}).scene.physics
    eq = physics["equilibrium"]
    assert eq["tolerance"] == cfg.equilibrium_tolerance
    assert eq["step_s"] == cfg.equilibrium_step_s
    for key in ("steps", "residual_max", "residual_p99", "converged"):
        assert len(eq[key]) == cfg.num_frames, key
    assert physics["quality"]["equilibrium_residual_max"] == max(eq["residual_max"])
    assert physics["action_mode"] == "static_equilibrium"
    assert eq["solver"] == "vbd"


def test_static_equilibrium_needs_vbd_with_self_contact():
    cfg = eq_config()
    cfg.sim.solver = "style3d"
    with pytest.raises(ValueError, match="equilibrium_solver vbd needs sim.solver vbd"):
        cfg.validate()
    cfg = eq_config()
    cfg.sim.self_contact = False
    with pytest.raises(ValueError, match="self_contact"):
        cfg.validate()


def test_two_worlds_in_one_model_stay_close_to_single_worlds():
    cfg = eq_config(num_frames=3, actions=("lift", "push"))
    seeds = [5, 6]
    singles = [record_worlds(cfg, [sample_world(cfg, np.random.default_rng(s))])[0][0]
               for s in seeds]
    batch = record_worlds(cfg, [sample_world(cfg, np.random.default_rng(s)) for s in seeds])[0]
    for single, rec in zip(singles, batch, strict=True):
        assert all(e.converged for e in rec.equilibrium)
        # each world's solve runs until the slowest world's has converged (a few more
        # steps, the same equilibrium within the batching bound of docs/generators.md)
        assert all(b.steps >= a.steps for a, b in zip(single.equilibrium, rec.equilibrium,
                                                     strict=True))
        assert np.abs(rec.frames - single.frames).mean() < 0.01
        assert np.abs(rec.frames - single.frames).max() < 0.1
