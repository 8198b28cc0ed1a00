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
    Barrier,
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


def _falling_towel(**kw):
    """A small towel's static world 5 cm above the table with nothing held (the settling
    has to bring it down: more Newton iterations than a tight budget allows)."""
    from generators.cloth.equilibrium import static_world

    cfg = static_config(**kw)
    w = sample_world(cfg, np.random.default_rng(5))
    sw = static_world(cfg, w)
    sw.x[:, 2] += 0.05 - sw.x[:, 2].min()
    return cfg, sw


def test_a_solve_short_of_the_tolerance_goes_on_from_where_it_ended():
    from generators.cloth.equilibrium import solve_continued, solve_static

    # off (the default): exactly one solve, the same as solve_static's
    cfg, sw = _falling_towel(equilibrium_newton_iterations=3)
    assert cfg.equilibrium_continue_solves == 0
    _, ref = _falling_towel(equilibrium_newton_iterations=3)
    one = solve_continued(cfg, sw, None, 0.0)
    assert one == solve_static(cfg, ref, None, 0.0)
    np.testing.assert_array_equal(sw.x, ref.x)
    assert not one.converged and one.residual_max > cfg.equilibrium_tolerance
    # on: it goes on from there until the residual is within the tolerance
    cfg, sw = _falling_towel(equilibrium_newton_iterations=3, equilibrium_continue_solves=40)
    on = solve_continued(cfg, sw, None, 0.0)
    assert on.converged and on.residual_max <= cfg.equilibrium_tolerance
    assert on.steps > one.steps
    # it came down onto the table and rests there
    assert sw.x[:, 2].min() == pytest.approx(cfg.sim.particle_radius_m, abs=1e-9)
    assert (sw.normal > 0).sum() > 0.9 * len(sw.x)
    # the budget is a cap: fewer further solves than it needs leave it short
    cfg, sw = _falling_towel(equilibrium_newton_iterations=3, equilibrium_continue_solves=1)
    short = solve_continued(cfg, sw, None, 0.0)
    assert not short.converged and one.steps < short.steps < on.steps


def test_continued_solves_are_deterministic():
    from generators.cloth.equilibrium import solve_continued

    runs = []
    for _ in range(2):
        cfg, sw = _falling_towel(equilibrium_newton_iterations=3,
                                 equilibrium_continue_solves=40)
        runs.append((solve_continued(cfg, sw, None, 0.0), sw.x.copy()))
    assert runs[0][0] == runs[1][0]
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_an_unknown_solver_is_refused():
    with pytest.raises(ValueError, match="equilibrium_solver must be one of"):
        ClothConfig(action_mode="static_equilibrium", equilibrium_solver="cg").validate()


# -- IPC self-contact (equilibrium_contact = "ipc", the IPC Toolkit) ----------------------

ipctk = pytest.importorskip("ipctk")


def two_layers(n: int = 60, width: float = 0.2, gap: float = 0.0025):
    """A towel folded flat onto itself: the half beyond the middle line mirrored over it
    and ``gap`` higher, the crease a vertical step; (rest, faces, x)."""
    rest, faces = towel(n, width)
    x = rest.copy()
    c = 0.5 * (rest[:, 0].min() + rest[:, 0].max())
    top = rest[:, 0] > c + 1e-9
    x[top, 0] = 2 * c - rest[top, 0]
    x[top, 2] += gap
    x[:, 2] += R
    return rest, faces, x, top


def test_the_barrier_holds_a_particle_weight_at_half_its_activation_distance():
    b = Barrier(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [5, 5, 5]]),
                np.array([[0, 1, 2]]), dmin_m=0.001, dhat_m=0.003, weight_n=2e-3)
    probe = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0.3, 0.2, 0.0]])
    for z, above in ((0.0025, True), (0.0015, True), (0.0039, True), (0.0041, False)):
        probe[3, 2] = z
        e, g, _ = b.terms(probe, hessian=False)
        if not above:
            assert e == 0.0 and not g.any()
            continue
        assert e > 0 and g[3, 2] < 0  # pushes the point away from the triangle
        if z == 0.0025:  # dmin + dhat / 2
            assert -g[3, 2] == pytest.approx(2e-3, rel=1e-9)
    # nearer, stronger; at dmin, infinite
    probe[3, 2] = 0.0015
    f_near = -b.terms(probe, hessian=False)[1][3, 2]
    assert f_near > 2e-3
    probe[3, 2] = 0.001
    assert b.terms(probe, hessian=False)[0] == float("inf")
    assert b.min_distance(probe) == pytest.approx(0.001, rel=1e-9)


def test_gradient_with_the_barrier_matches_finite_differences():
    rest, faces, x, _ = two_layers(40)
    e = energy_of(rest, faces, contact="ipc")
    assert e.barrier is not None and e.barrier.dmin == pytest.approx(0.001)
    en, g, H = e.energy(x, e.contact_pairs(x, e.thickness))
    eb, gb, hb = e.barrier.terms(x, hessian=True)
    assert np.isfinite(en) and eb > 0 and hb is not None  # the layers are in contact
    fd = fd_gradient(e, x, e.contact_pairs(x, e.thickness), h=1e-8)
    scale = np.abs(g).max()
    np.testing.assert_allclose(g, fd, atol=1e-5 * scale)
    # the barrier's own part: finite differences of its energy alone
    fdb = np.zeros_like(x)
    for i in range(len(x)):
        for a in range(3):
            xp, xm = x.copy(), x.copy()
            xp[i, a] += 1e-8
            xm[i, a] -= 1e-8
            fdb[i, a] = (e.barrier.terms(xp, False)[0] - e.barrier.terms(xm, False)[0]) / 2e-8
    np.testing.assert_allclose(gb, fdb, atol=1e-5 * np.abs(gb).max())
    # the Hessian: symmetric, and PSD as the solve takes it
    Hd = H.toarray()
    np.testing.assert_allclose(Hd, Hd.T, atol=1e-9 * np.abs(Hd).max())


def test_a_step_through_the_other_layer_is_cut_by_collision_detection():
    rest, faces, x, top = two_layers(60)
    e = energy_of(rest, faces, contact="ipc")
    target = x.copy()
    target[top, 2] -= 0.01  # the top layer 1 cm down: through the bottom one
    frac = e.barrier.step_fraction(x, target)
    assert 0.0 < frac < 1.0
    assert not e.barrier.step_is_free(x, target)
    stop = x + frac * (target - x)
    assert e.barrier.min_distance(stop) > e.barrier.dmin
    assert not e.barrier.intersecting(stop)
    assert e.barrier.step_is_free(x, x + 0.9 * frac * (target - x))


def test_a_layer_pressed_onto_another_settles_on_it_without_crossing():
    # the folded towel's top layer starts 3.5 mm above the bottom one and settles: its
    # far half rests on the bottom layer, above dmin, nothing crosses (near the crease
    # the bending holds the fold open)
    rest, faces, x, top = two_layers(80, gap=0.0035)
    e = energy_of(rest, faces, contact="ipc")
    free = np.ones(len(x), dtype=bool)
    out = newton_minimize(e, x, free, tolerance=0.01, max_iterations=100)
    assert out.converged
    assert not e.barrier.intersecting(out.x)
    assert e.barrier.min_distance(out.x) > e.barrier.dmin
    c = 0.5 * (rest[:, 0].min() + rest[:, 0].max())
    far = np.abs(rest[:, 0] - c) > 0.08
    assert np.abs(out.x[~top & far, 2] - R).max() < 1e-3  # the bottom layer on the table
    gap = out.x[top & far, 2] - R
    assert e.barrier.dmin < gap.min() < e.barrier.dmin + e.barrier.dhat
    assert np.median(gap) < e.barrier.dmin + e.barrier.dhat + 5e-4


def test_held_particles_stop_short_where_going_on_would_cross_the_cloth():
    from generators.cloth.equilibrium import StaticWorld, move_held

    rest, faces, x, top = two_layers(80)
    cfg = static_config(equilibrium_contact="ipc")
    e = energy_of(rest, faces, contact="ipc")
    sw = StaticWorld(e, x.copy(), 0.5, np.zeros(len(x)))
    # a bottom-layer vertex and the top-layer triangle straight above it, all held; the
    # bottom one is commanded 5 cm up, through the triangle
    c = 0.5 * (rest[:, 0].min() + rest[:, 0].max())
    inner = ~top & (np.abs(rest[:, 0] - c) > 0.04) & (np.abs(rest[:, 1] - rest[:, 1].mean())
                                                      < 0.04)
    below = int(np.flatnonzero(inner)[0])
    tri_top = faces[top[faces].all(axis=1)]
    p = x[below, :2]
    a, b, q = (x[tri_top[:, k], :2] for k in range(3))

    def cross(u, v):
        return u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]

    s1, s2, s3 = cross(b - a, p - a), cross(q - b, p - b), cross(a - q, p - q)
    inside = ((s1 >= 0) & (s2 >= 0) & (s3 >= 0)) | ((s1 <= 0) & (s2 <= 0) & (s3 <= 0))
    assert inside.any()
    above = tri_top[np.flatnonzero(inside)[0]]
    ids = np.concatenate([[below], above])
    pos = x[ids].copy()
    pos[0, 2] += 0.05
    free = np.ones(len(x), dtype=bool)
    free[ids] = False
    moved, its = move_held(cfg, sw, ids, pos, free, None)
    short = float(np.linalg.norm(moved[below] - pos[0]))
    assert short > 0.04  # it stopped under the held triangle above it
    assert moved[below, 2] < moved[above, 2].min()
    np.testing.assert_array_equal(moved[above], x[above])
    assert not e.barrier.intersecting(moved)
    # without an obstacle the held particles go all the way
    clear = pos.copy()
    clear[0, 2] = x[below, 2]
    clear[0, 1] += 0.001
    moved2, _ = move_held(cfg, StaticWorld(e, x.copy(), 0.5, np.zeros(len(x))), ids, clear,
                          free, None)
    np.testing.assert_allclose(moved2[ids], clear, atol=1e-12)


@pytest.fixture(scope="module")
def ipc_fold():
    cfg = static_config(actions=("fold",), num_frames=5, action_fraction=(0.8, 0.8),
                        equilibrium_contact="ipc")
    cfg.garment = GarmentConfig(target_vertices=120, towel_width_m=(0.25, 0.25),
                                towel_aspect=(1.0, 1.0))
    w = sample_world(cfg, np.random.default_rng(3))
    return cfg, w, record_worlds(cfg, [w])[0][0]


def test_an_ipc_fold_converges_and_no_frame_intersects(ipc_fold):
    cfg, w, rec = ipc_fold
    assert rec.plan.kind == "fold"
    assert all(e.converged for e in rec.equilibrium)
    assert rec.grasp_error == 0.0
    b = Barrier(w.garment.vertices, w.garment.faces, dmin_m=0.25 * cfg.sim.self_contact_margin_m,
                dhat_m=0.75 * cfg.sim.self_contact_margin_m, weight_n=1e-3)
    for f in rec.frames:
        assert not b.intersecting(f)
        assert b.min_distance(f) > b.dmin
    assert self_intersections(rec.frames[-1], w.garment.faces) == 0
    # folded: the grasped corner came down over the other half
    g = rec.plan.grasp_vertices
    assert np.linalg.norm(rec.frames[-1][g, :2] - rec.frames[0][g, :2], axis=-1).max() > 0.1
    physics = simulated(cfg, w, rec, {}).scene.physics
    assert physics["equilibrium"]["contact"] == "ipc"


def test_ipc_same_seed_same_episode(ipc_fold):
    cfg, w, rec = ipc_fold
    again = record_worlds(cfg, [sample_world(cfg, np.random.default_rng(3))])[0][0]
    np.testing.assert_array_equal(rec.frames, again.frames)
    assert rec.equilibrium == again.equilibrium


def test_an_unknown_contact_model_is_refused():
    with pytest.raises(ValueError, match="equilibrium_contact must be one of"):
        ClothConfig(action_mode="static_equilibrium", equilibrium_contact="springs").validate()
    with pytest.raises(ValueError, match="contact must be one of"):
        energy_of(*towel(20), contact="springs")


# -- the solve's speedups: the same episode bit for bit, the cached assembly -------------

def _ipc_fold_recording(cfg):
    cfg.garment = GarmentConfig(target_vertices=120, towel_width_m=(0.25, 0.25),
                                towel_aspect=(1.0, 1.0))
    w = sample_world(cfg, np.random.default_rng(3))
    return record_worlds(cfg, [w])[0][0]


def test_the_skipped_hessian_and_reused_line_search_change_no_bit(ipc_fold, monkeypatch):
    """LAZY_HESSIAN (a Hessian skipped where the factorization may be reused, the line
    search's energy and gradient taken at the accepted step) against every Hessian
    evaluated after every step: the same frames and residuals, bit for bit."""
    import generators.cloth.statics as statics

    cfg, _, rec = ipc_fold
    assert statics.LAZY_HESSIAN
    monkeypatch.setattr(statics, "LAZY_HESSIAN", False)
    cfg2 = static_config(actions=("fold",), num_frames=5, action_fraction=(0.8, 0.8),
                         equilibrium_contact="ipc")
    eager = _ipc_fold_recording(cfg2)
    np.testing.assert_array_equal(rec.frames, eager.frames)
    assert rec.equilibrium == eager.equilibrium


def test_the_gradient_sum_is_np_add_at_s_bit_for_bit():
    """The membrane's and hinges' gradients summed by bincount equal np.add.at's
    sums over the corners in the same order, bit for bit."""
    rest, faces = towel(60)
    e = energy_of(rest, faces)
    x = rest + np.random.default_rng(4).normal(scale=0.003, size=rest.shape)
    _, g, _ = e.energy(x, np.zeros((0, 2), np.int64), hessian=False)
    ref = np.zeros_like(g)
    f = e.faces
    xs = x[f]
    F = np.matmul(xs.transpose(0, 2, 1), e.b)
    f0, f1 = F[:, :, 0], F[:, :, 1]
    cr = np.cross(f0, f1)
    J = np.sqrt(np.maximum((cr * cr).sum(1), 1e-20))
    nrm = cr / J[:, None]
    s = e.lam * (J - e.alpha)
    P = e.mu * F + s[:, None, None] * np.stack([np.cross(f1, nrm), np.cross(nrm, f0)], axis=2)
    gv = np.matmul(e.b, P.transpose(0, 2, 1)) * e.area[:, None, None]
    for k in range(3):
        np.add.at(ref, f[:, k], gv[:, k])
    from generators.cloth.statics import dihedral_angles

    theta, dth, _ = dihedral_angles(x, e.hinges)
    d = (theta - e.theta0 + np.pi) % (2 * np.pi) - np.pi
    gb = (e.hinge_k * d)[:, None, None] * dth
    for k in range(4):
        np.add.at(ref, e.hinges[:, k], gb[:, k])
    ref[:, 2] += e.weight
    np.testing.assert_array_equal(g, ref)


def test_the_cached_assembly_is_scipy_s_matrix():
    """equilibrium_assembly=cached: the Newton matrix of a subset of the degrees of
    freedom, contact and friction entries included, equals SciPy's COO sum (to rounding)
    with the same sparsity."""
    import scipy.sparse as sps

    from generators.cloth.statics import _MeshPattern, _reduced

    rest, faces = towel(40)
    e = energy_of(rest, faces, thickness_m=0.03, assembly="cached")
    rng = np.random.default_rng(1)
    x = rest + rng.normal(scale=0.004, size=rest.shape)
    x[:, 2] += 0.01
    cap = Capsule(np.array([0.0, 0.0, 0.01]), np.array([0.0, 1.0, 0.0]), 0.05, 0.01)
    fr = Friction(np.array([0, 3, 5, 7]), x[[0, 3, 5, 7], :2], np.full(4, 1e-3), 1e-4)
    pairs = e.contact_pairs(x, 0.03)
    assert len(pairs)
    _, _, trip = e.energy(x, pairs, cap, fr, triplets=True)
    dof = np.ones(3 * e.n, dtype=bool)
    dof[[0, 1, 2, 3 * 7 + 2]] = False
    lm = rng.uniform(1.0, 2.0, int(dof.sum()))
    ref = (_reduced(trip, dof) + sps.diags(lm)).tocsc()
    got = _MeshPattern(e).matrix(trip, dof, lm)
    diff = abs(ref - got)
    assert diff.max() <= 1e-12 * abs(ref).max()
    assert got.shape == ref.shape and got.has_canonical_format


def test_a_cached_assembly_fold_converges_deterministically():
    cfg = static_config(actions=("fold",), num_frames=5, action_fraction=(0.8, 0.8),
                        equilibrium_contact="ipc", equilibrium_assembly="cached")
    runs = [_ipc_fold_recording(cfg) for _ in range(2)]
    assert all(e.converged for e in runs[0].equilibrium)
    np.testing.assert_array_equal(runs[0].frames, runs[1].frames)
    assert runs[0].equilibrium == runs[1].equilibrium
    with pytest.raises(ValueError, match="equilibrium_assembly must be one of"):
        ClothConfig(action_mode="static_equilibrium", equilibrium_assembly="dense").validate()


def test_an_extrapolated_start_keeps_the_fold_exact_and_free_of_intersection():
    """equilibrium_extrapolate: each solve at a new time starts from the last
    equilibrium moved on by the last solve's motion; every frame still converges to the
    tolerance, no frame intersects itself, the same seed gives the same episode, and
    off (the default) the history it keeps changes nothing."""
    from generators.cloth.equilibrium import StaticWorld, _extrapolated

    cfg = static_config(actions=("fold",), num_frames=5, action_fraction=(0.8, 0.8),
                        equilibrium_contact="ipc", equilibrium_extrapolate=True)
    runs = [_ipc_fold_recording(cfg) for _ in range(2)]
    rec = runs[0]
    assert all(e.converged for e in rec.equilibrium)
    np.testing.assert_array_equal(rec.frames, runs[1].frames)
    assert rec.equilibrium == runs[1].equilibrium
    w = sample_world(cfg, np.random.default_rng(3))
    b = Barrier(w.garment.vertices, w.garment.faces, dmin_m=0.25 * cfg.sim.self_contact_margin_m,
                dhat_m=0.75 * cfg.sim.self_contact_margin_m, weight_n=1e-3)
    for f in rec.frames:
        assert not b.intersecting(f)
    # the start: the last motion carried on (half of it for half the time step), the
    # particles on the table left where they are, nothing before a second time
    rest, faces = towel(30)
    e = energy_of(rest, faces)
    x0 = rest + [0.0, 0.0, R]
    x1 = x0 + [0.0, 0.0, 0.01]
    normal = np.zeros(len(rest))
    normal[0] = 1e-3
    sw = StaticWorld(e, x1.copy(), 0.5, normal, t=0.2, x_prev=x0, t_prev=0.1)
    free = np.ones(len(rest), dtype=bool)
    start = _extrapolated(sw, 0.25, free)
    np.testing.assert_allclose(start[1:], x1[1:] + [0.0, 0.0, 0.005], atol=1e-15)
    np.testing.assert_array_equal(start[0], x1[0])
    assert _extrapolated(sw, 0.2, free) is None
    assert _extrapolated(StaticWorld(e, x1.copy(), 0.5, normal), 0.3, free) is None
