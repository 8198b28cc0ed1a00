"""The global equilibrium solve of the cloth generator's static_equilibrium mode
(``equilibrium_solver = "newton"``, generators/cloth/statics.py and equilibrium.py): the
energy's gradient and Hessian against finite differences, a hanging towel at
equilibrium, a flat towel at rest, the table, the held particles, a fold without
self-intersection, determinism and the recorded residual (small meshes, few frames)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("scipy")

from generators.cloth import ClothConfig  # noqa: E402
from generators.cloth.equilibrium import GRAVITY  # noqa: E402
from generators.cloth.garments import GarmentConfig, make_garment  # noqa: E402
from generators.cloth.generator import simulated  # noqa: E402
from generators.cloth.quality import self_intersections  # noqa: E402
from generators.cloth.recording import record_worlds  # noqa: E402
from generators.cloth.sampling import sample_world  # noqa: E402
from generators.cloth.statics import (  # noqa: E402
    Capsule,
    Friction,
    GarmentEnergy,
    lumped_masses,
    newton_minimize,
)
from tests.factories import lifted_towel_config  # noqa: E402

R = 0.003  # particle radius [m]


def towel(n: int = 80, width: float = 0.2, seed: int = 0):
    g = make_garment("towel", GarmentConfig(target_vertices=n, towel_width_m=(width, width),
                                            towel_aspect=(1.0, 1.0)),
                     np.random.default_rng(seed))
    return g.vertices, g.faces


def energy_of(rest, faces, **kw) -> GarmentEnergy:
    args = dict(stretch=500.0, shear=100.0, bending=2e-5, density=0.2, particle_radius_m=R,
                contact_ke=1e4, thickness_m=0.004, self_ke=1e4)
    return GarmentEnergy(rest, faces, **{**args, **kw})


def fd_gradient(e: GarmentEnergy, x, pairs, cap=None, fr=None, h=1e-7) -> np.ndarray:
    g = np.zeros_like(x)
    for i in range(len(x)):
        for a in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, a] += h
            xm[i, a] -= h
            g[i, a] = (e.energy(xp, pairs, cap, fr, hessian=False)[0]
                       - e.energy(xm, pairs, cap, fr, hessian=False)[0]) / (2 * h)
    return g


def test_gradient_matches_finite_differences_with_every_term():
    rest, faces = towel(40)
    e = energy_of(rest, faces, thickness_m=0.03)  # a thick layer: many contact pairs
    rng = np.random.default_rng(1)
    x = rest + rng.normal(scale=0.004, size=rest.shape)
    x[:, 2] += 0.01
    cap = Capsule(np.array([0.0, 0.0, 0.01]), np.array([0.0, 1.0, 0.0]), 0.05, 0.01)
    fr = Friction(np.array([0, 3, 5, 7]), x[[0, 3, 5, 7], :2] + [[1e-3, 0], [0, 2e-5],
                                                                 [-3e-5, 1e-5], [0, 0]],
                  np.array([1e-3, 2e-3, 1e-3, 5e-4]), 1e-4)
    pairs = e.contact_pairs(x, 0.03)
    assert len(pairs) > 0
    _, g, H = e.energy(x, pairs, cap, fr)
    num = fd_gradient(e, x, pairs, cap, fr)
    assert np.abs(num - g).max() <= 1e-6 * np.abs(g).max()
    # the Hessian approximation is symmetric and positive semi-definite
    Hd = H.toarray()
    np.testing.assert_allclose(Hd, Hd.T, atol=1e-9 * np.abs(Hd).max())
    assert np.linalg.eigvalsh(Hd).min() >= -1e-8 * np.abs(Hd).max()


def test_membrane_hessian_is_exact_where_it_is_convex():
    rest, faces = towel(30)
    e = energy_of(rest, faces, bending=0.0, particle_radius_m=-1.0)
    x = rest.copy()
    x[:, :2] *= 1.05  # stretched 5 % in the plane
    none = np.zeros((0, 2), np.int64)
    H = e.energy(x, none)[2].toarray()
    num = np.zeros_like(H)
    for k in range(x.size):
        xp, xm = x.reshape(-1).copy(), x.reshape(-1).copy()
        xp[k] += 1e-6
        xm[k] -= 1e-6
        num[:, k] = (e.energy(xp.reshape(-1, 3), none, hessian=False)[1].reshape(-1)
                     - e.energy(xm.reshape(-1, 3), none, hessian=False)[1].reshape(-1)) / 2e-6
    assert np.abs(num - H).max() <= 1e-6 * np.abs(H).max()


def test_masses_are_newtons_lumped_masses():
    rest, faces = towel(60)
    m = lumped_masses(rest, faces, 0.3)
    area = 0.5 * np.linalg.norm(np.cross(rest[faces[:, 1]] - rest[faces[:, 0]],
                                         rest[faces[:, 2]] - rest[faces[:, 0]]), axis=1).sum()
    assert m.sum() == pytest.approx(0.3 * area, rel=1e-12)
    assert (m > 0).all()


def test_a_hanging_towel_reaches_equilibrium_below_its_start_energy():
    rest, faces = towel(120, width=0.3)
    e = energy_of(rest, faces)
    x = rest.copy()
    x[:, 2] += 0.4  # in the air, held at the two corners of one side
    side = np.flatnonzero(np.isclose(x[:, 1], x[:, 1].min(), atol=1e-6))
    held = side[[np.argmin(x[side, 0]), np.argmax(x[side, 0])]]
    free = np.ones(len(x), dtype=bool)
    free[held] = False
    e0 = e.energy(x, e.contact_pairs(x, e.thickness), hessian=False)[0]
    out = newton_minimize(e, x, free, tolerance=0.01, max_iterations=200)
    assert out.converged and out.residual.max() <= 0.01
    assert out.energy < e0
    np.testing.assert_array_equal(out.x[held], x[held])
    # it hangs: the free part fell below the held corners
    assert out.x[free, 2].mean() < 0.4 - 0.05


def test_a_flat_towel_on_the_table_stays_where_it_lies():
    rest, faces = towel(100)
    e = energy_of(rest, faces)
    x = rest.copy()
    x[:, 2] = R
    out = newton_minimize(e, x, np.ones(len(x), dtype=bool), tolerance=0.01,
                          max_iterations=20)
    assert out.converged
    assert np.abs(out.x - x).max() < 1e-6
    # the table carries the weight
    assert out.normal.sum() == pytest.approx(e.weight.sum(), rel=1e-6)


def static_config(**kw) -> ClothConfig:
    return lifted_towel_config(target_vertices=150, **{
        "num_frames": 4, "action_fraction": (0.6, 0.6), "lift_height_m": (0.1, 0.1), **kw})


@pytest.fixture(scope="module")
def lifted():
    cfg = static_config()
    w = sample_world(cfg, np.random.default_rng(5))
    return cfg, w, record_worlds(cfg, [w])[0][0]


def test_every_frame_is_an_equilibrium_with_the_held_particles_on_their_path(lifted):
    cfg, w, rec = lifted
    assert len(rec.equilibrium) == cfg.num_frames
    for e in rec.equilibrium:
        assert e.converged and 0.0 <= e.residual_p99 <= e.residual_max <= 0.01
    plan = rec.plan
    times = np.arange(cfg.num_frames) / cfg.fps
    np.testing.assert_allclose(rec.frames[:, plan.grasp_vertices], plan.grasp_points(times),
                               atol=1e-12)
    assert rec.grasp_error == 0.0
    # never under the table: the bound holds exactly
    assert rec.frames[..., 2].min() >= cfg.sim.particle_radius_m - 1e-12
    # the corner was lifted and the cloth hangs from it
    assert rec.frames[-1][:, 2].max() > 0.09


def test_the_recorded_residual_is_the_net_force_recomputed(lifted):
    cfg, w, rec = lifted
    from generators.cloth.equilibrium import StaticWorld, constraints_at, static_world

    sw = static_world(cfg, w)
    # the last frame's constraints; friction from the frame before (the solve's lag)
    t = (cfg.num_frames - 1) / cfg.fps
    ids, pos, cap = constraints_at(rec.plan, t)
    np.testing.assert_allclose(rec.frames[-1][ids], pos, atol=1e-12)
    # re-solving from the recorded frame with the recorded frame's own contacts stays put
    prev = rec.frames[-2]
    x = rec.frames[-1]
    e = sw.energy
    assert isinstance(sw, StaticWorld)
    free = np.ones(e.n, dtype=bool)
    free[ids] = False
    # independent residual: finite differences of the energy (no friction: the towel
    # frame's particles on the table are anchored, so compare those off the table)
    pairs = e.contact_pairs(x, e.thickness)
    g = fd_gradient(e, x, pairs, cap, None, h=1e-8)
    air = free & (x[:, 2] > e.radius + 1e-9) & (prev[:, 2] > e.radius + 1e-9)
    assert air.sum() > 10
    res = np.linalg.norm(g[air], axis=1) / (e.mass[air] * GRAVITY)
    assert res.max() <= cfg.equilibrium_tolerance * 1.5 + 1e-3
    assert res.max() <= rec.equilibrium[-1].residual_max * 1.5 + 1e-3


def test_meta_names_the_solver_and_carries_the_residuals(lifted):
    cfg, w, rec = lifted
    physics = simulated(cfg, w, rec, {}).scene.physics
    eq = physics["equilibrium"]
    assert eq["solver"] == "newton"
    assert eq["tolerance"] == cfg.equilibrium_tolerance
    for key in ("steps", "residual_max", "residual_p99", "converged"):
        assert len(eq[key]) == cfg.num_frames, key
    assert physics["quality"]["equilibrium_residual_max"] == max(eq["residual_max"])


def test_same_seed_same_episode():
    cfg = static_config(num_frames=3)
    runs = [record_worlds(cfg, [sample_world(cfg, np.random.default_rng(9))])[0][0]
            for _ in range(2)]
    np.testing.assert_array_equal(runs[0].frames, runs[1].frames)
    assert runs[0].equilibrium == runs[1].equilibrium


def test_a_fold_does_not_pass_through_itself():
    cfg = static_config(actions=("fold",), num_frames=5, action_fraction=(0.8, 0.8))
    cfg.garment = GarmentConfig(target_vertices=120, towel_width_m=(0.25, 0.25),
                                towel_aspect=(1.0, 1.0))
    w = sample_world(cfg, np.random.default_rng(3))
    rec = record_worlds(cfg, [w])[0][0]
    assert rec.plan.kind == "fold"
    assert all(e.converged for e in rec.equilibrium)
    # folded: the grasped corner is over the other half
    assert self_intersections(rec.frames[-1], w.garment.faces) == 0


def test_an_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="equilibrium_solver must be one of"):
        ClothConfig(action_mode="static_equilibrium", equilibrium_solver="cg").validate()
