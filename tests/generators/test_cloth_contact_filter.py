"""A cloth model's build: the sparse two-ring self-contact filters (a hand-checked
square, Newton's own lists on real garments of several worlds, the solver's two ways in)
and the per-world colouring (each world's colours are Newton's for it alone)."""

import numpy as np
import pytest

pytest.importorskip("newton")

from generators.cloth import ClothConfig  # noqa: E402
from generators.cloth.contact_filter import external_maps, topological_filters  # noqa: E402
from generators.cloth.garments import GarmentConfig  # noqa: E402
from generators.cloth.sampling import sample_world  # noqa: E402
from generators.cloth.sim import WorldSpec, build_model, make_vbd_solver  # noqa: E402


def _rows(flat, offsets):
    return [sorted(flat[offsets[i]:offsets[i + 1]].tolist()) for i in range(len(offsets) - 1)]


def test_square_of_two_triangles_by_hand():
    # 3 - 2
    # | / |     triangles T0 = (0, 1, 2), T1 = (0, 2, 3); edges e0..e4 below
    # 0 - 1
    edges = np.array([[-1, -1, 0, 1], [-1, -1, 1, 2], [1, 3, 2, 0], [-1, -1, 2, 3],
                      [-1, -1, 3, 0]])
    f = topological_filters(edges, np.array([[0, 1, 2], [0, 2, 3]]), 4)
    # vertex 1 touches T0 only; its neighbours 0 and 2 touch both: it ignores T1; the
    # diagonal's ends touch both triangles, so they ignore none
    assert _rows(f.vertex_tris, f.vertex_tris_offsets) == [[], [1], [], [0]]
    # edge (1, 2): vertices next to 1 or 2 are 0 and 3; edges ending there are e0, e2, e3,
    # e4; those ending at 1 or 2 (e0, e1, e2, e3) stay in play: it ignores e4 alone
    assert _rows(f.edge_edges, f.edge_edges_offsets) == [[3], [4], [], [0], [1]]
    assert f.vertex_tris.dtype == f.edge_edges_offsets.dtype == np.int32
    vmap, emap = external_maps(f)
    assert sorted(vmap) == [1, 3] and vmap[1].tolist() == [1]
    assert sorted(emap) == [0, 1, 3, 4] and emap[4].tolist() == [1]


def test_edge_ends_outside_the_particles_are_refused():
    with pytest.raises(ValueError, match="particle ids"):
        topological_filters(np.array([[-1, -1, 0, 5]]), np.zeros((0, 3), int), 3)


def _model(n_worlds=3):
    import warp as wp

    cfg = ClothConfig()
    cfg.garment = GarmentConfig(target_vertices=150)
    specs = []
    for i, kind in zip(range(n_worlds), ("towel", "tshirt", "shorts"), strict=False):
        cfg.subtypes = (kind,)
        w = sample_world(cfg, np.random.default_rng(i))
        specs.append(WorldSpec(w.initial, w.garment.vertices, w.garment.faces, w.material))
    return cfg, build_model(specs, cfg.sim, wp.get_device("cpu")).model


def test_the_same_lists_as_newtons_loops_on_three_garments():
    from newton._src.geometry.tri_mesh_collision import TriMeshCollisionDetector

    _, model = _model()
    newton_det = TriMeshCollisionDetector(model, topological_contact_filter_threshold=2)
    f = topological_filters(model.edge_indices.numpy(), model.tri_indices.numpy(),
                            model.particle_count)
    assert len(f.edge_edges) > 10 * model.edge_count // 2  # not a trivial filter
    for ours, theirs in [(f.vertex_tris, "vertex_triangle_filtering_list"),
                         (f.vertex_tris_offsets, "vertex_triangle_filtering_list_offsets"),
                         (f.edge_edges, "edge_filtering_list"),
                         (f.edge_edges_offsets, "edge_filtering_list_offsets")]:
        np.testing.assert_array_equal(ours, getattr(newton_det, theirs).numpy())


def test_the_solver_gets_them_directly_or_through_its_public_maps():
    import newton

    cfg, model = _model(2)
    f = topological_filters(model.edge_indices.numpy(), model.tri_indices.numpy(),
                            model.particle_count)
    direct = newton.CollisionPipeline(model, soft_contact_gap=cfg.sim.particle_radius_m)
    make_vbd_solver(model, direct, cfg.sim)
    # the fallback where the pipeline's detector cannot be reached
    vmap, emap = external_maps(f)
    mapped = newton.CollisionPipeline(model, soft_contact_gap=cfg.sim.particle_radius_m)
    newton.solvers.SolverVBD(model, collision_pipeline=mapped,
                             integrate_with_external_rigid_solver=True,
                             particle_enable_self_contact=True,
                             particle_topological_contact_filter_threshold=1,
                             particle_external_vertex_contact_filtering_map=vmap,
                             particle_external_edge_contact_filtering_map=emap)
    for pipeline in (direct, mapped):
        det = pipeline._soft_self_contact_detector  # read only, to compare
        for ours, theirs in [(f.vertex_tris, "vertex_triangle_filtering_list"),
                             (f.vertex_tris_offsets, "vertex_triangle_filtering_list_offsets"),
                             (f.edge_edges, "edge_filtering_list"),
                             (f.edge_edges_offsets, "edge_filtering_list_offsets")]:
            np.testing.assert_array_equal(getattr(det, theirs).numpy(), ours)


def test_each_world_is_coloured_as_it_is_alone():
    import dataclasses

    import warp as wp

    from generators.cloth.sim import SOLVERS

    cfg = ClothConfig()
    cfg.garment = GarmentConfig(target_vertices=150)
    specs = []
    for seed, kind in enumerate(("towel", "tshirt")):
        cfg.subtypes = (kind,)
        w = sample_world(cfg, np.random.default_rng(seed))
        specs.append(WorldSpec(w.initial, w.garment.vertices, w.garment.faces, w.material))
    cpu = wp.get_device("cpu")

    def colours(model, lo=0, hi=None):
        hi = model.particle_count if hi is None else hi
        out = []
        for g in model.particle_color_groups:
            g = g.numpy()
            out.append(sorted((g[(g >= lo) & (g < hi)] - lo).tolist()))
        return [c for c in out if c]

    ours = build_model(specs, cfg.sim, cpu)
    n0 = ours.counts[0]
    # Newton's own colouring of one world alone
    vbd = SOLVERS["vbd"]
    SOLVERS["vbd"] = dataclasses.replace(vbd, finish=lambda b, _w: b.color(include_bending=True))
    try:
        alone = [build_model([spec], cfg.sim, cpu).model for spec in specs]
    finally:
        SOLVERS["vbd"] = vbd
    assert colours(ours.model, 0, n0) == colours(alone[0])
    assert colours(ours.model, n0) == colours(alone[1])
