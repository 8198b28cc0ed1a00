"""Procedural garment meshes: manifold, well shaped, near-uniform, deterministic."""

import numpy as np
import pytest

from generators.cloth.garments import KINDS, GarmentConfig, make_garment


def _edges(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0, return_counts=True)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_garment_mesh_quality(kind, seed):
    cfg = GarmentConfig(edge_length_m=0.025)
    g = make_garment(kind, cfg, np.random.default_rng(seed))
    v, f = g.vertices, g.faces
    assert np.all(v[:, 2] == 0) and f.max() < len(v) and len(np.unique(f)) == len(v)
    edges, counts = _edges(f)
    assert counts.max() <= 2  # two-manifold with boundary
    # the boundary edges form one closed loop: every boundary vertex has two of them
    b = edges[counts == 1]
    assert np.all(np.bincount(b.ravel(), minlength=len(v))[np.unique(b)] == 2)
    assert len(b) == len(np.unique(b))  # one loop's worth of vertices
    p0, p1, p2 = v[f[:, 0], :2], v[f[:, 1], :2], v[f[:, 2], :2]
    cross = (p1 - p0)[:, 0] * (p2 - p0)[:, 1] - (p1 - p0)[:, 1] * (p2 - p0)[:, 0]
    assert (cross > 0).all()  # counter-clockwise, no degenerate triangles
    h = cfg.edge_length_m
    assert (0.5 * cross).min() > 0.05 * h * h
    lengths = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    assert 0.85 * h < lengths.mean() < 1.15 * h and lengths.max() < 2.0 * h
    assert g.uv.shape == (len(f), 3, 2) and g.uv.min() >= 0 and g.uv.max() <= 1
    # one connected piece
    parent = np.arange(len(v))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, c in edges:
        parent[find(a)] = find(c)
    assert len({find(i) for i in range(len(v))}) == 1


def test_garments_are_deterministic_and_vary():
    a = make_garment("tshirt", GarmentConfig(), np.random.default_rng(5))
    b = make_garment("tshirt", GarmentConfig(), np.random.default_rng(5))
    c = make_garment("tshirt", GarmentConfig(), np.random.default_rng(6))
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)
    assert a.params != c.params


def test_garment_parameters_are_in_range():
    cfg = GarmentConfig()
    g = make_garment("towel", cfg, np.random.default_rng(3))
    w, length = np.ptp(g.vertices[:, 0]), np.ptp(g.vertices[:, 1])
    assert abs(w - g.params["width_m"]) < 0.01 and abs(length - g.params["length_m"]) < 0.01
    assert cfg.towel_width_m[0] <= g.params["width_m"] <= cfg.towel_width_m[1]


def test_bad_garment_config():
    with pytest.raises(ValueError, match="edge_length_m"):
        make_garment("towel", GarmentConfig(edge_length_m=1.0), np.random.default_rng(0))
    with pytest.raises(ValueError, match="unknown garment"):
        make_garment("skirt", GarmentConfig(), np.random.default_rng(0))


def _area(g) -> float:
    v, f = g.vertices, g.faces
    return float(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]],
                                               v[f[:, 2]] - v[f[:, 0]]), axis=1).sum())


@pytest.mark.parametrize("kind", ["towel", "tshirt", "shorts"])
def test_garment_areas_lie_in_their_ranges(kind):
    cfg = GarmentConfig(edge_length_m=0.03)
    for seed in range(12):
        g = make_garment(kind, cfg, np.random.default_rng(seed))
        area, p = _area(g), g.params
        if kind == "towel":
            # a rectangle of the sampled size, less a little at the rounded corners
            rect = p["width_m"] * p["length_m"]
            assert 0.97 * rect < area <= rect, (seed, area, rect)
            lo = cfg.towel_width_m[0] ** 2 * cfg.towel_aspect[0]
            hi = cfg.towel_width_m[1] ** 2 * cfg.towel_aspect[1]
            assert lo * 0.97 < area <= hi
        elif kind == "tshirt":
            # more than the narrower body alone, less than the body's box plus two sleeves
            body_lo = min(p["waist_m"], p["chest_m"]) * p["length_m"] * 0.8
            box = max(p["waist_m"], p["chest_m"]) * p["length_m"]
            sleeves = 2 * p["sleeve_length_m"] * p["sleeve_width_m"]
            assert body_lo < area < box + sleeves, (seed, area)
        else:
            # the hip band above the crotch at least, the two legs' boxes at most
            band = p["waist_m"] * p["crotch_m"] * 0.5
            box = (p["waist_m"] + 2 * p["leg_width_m"]) * (p["crotch_m"] + p["leg_length_m"])
            assert band < area < box, (seed, area)
