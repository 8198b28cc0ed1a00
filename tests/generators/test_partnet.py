"""PartNet-Mobility loading, on a fixture in the dataset's folder layout
(tests/factories.py)."""

import numpy as np
import pytest

from generators.articulated import GENERATOR, ArticulatedConfig
from generators.articulated.partnet import find_objects, load_partnet
from generators.registry import Rejected
from pz_dataset.config import from_dict
from pz_dataset.validate import check_episode
from tests.factories import write_partnet_fixture


@pytest.fixture(scope="module")
def partnet_root(tmp_path_factory):
    """One y-up object: a cabinet body, a door (revolute) and a drawer (prismatic)."""
    return write_partnet_fixture(tmp_path_factory.mktemp("partnet"))


def test_load_partnet(partnet_root):
    [folder] = find_objects(partnet_root)
    spec = load_partnet(folder, up="y")
    assert spec.family == "partnet:StorageFurniture:40147"
    assert sorted(p.joint_type for p in spec.parts) == ["hinge", "slide"]
    v = spec.base_mesh[0]
    assert abs(v[:, 2].min()) < 1e-9 and abs(v[:, 2].max() - 1.0) < 1e-9  # z up, unit height
    slide = next(p for p in spec.parts if p.joint_type == "slide")
    assert abs(slide.range[1] - 0.3) < 1e-9  # the body is 1 unit tall already


def test_generate_from_partnet(partnet_root):
    cfg = from_dict(ArticulatedConfig, {
        "partnet_root": str(partnet_root), "min_moving_points": 10, "min_moving_flow_px": 1.0,
        "observer": {"camera": {"height": 64, "width": 64}, "gates": {"min_points": 40}}})
    eps = []
    for seed in range(40):
        try:
            eps.append(GENERATOR.generate(cfg, seed=seed, episode_id=f"p{seed}"))
        except Rejected:
            continue
        if len(eps) == 3:
            break
    assert eps, "every PartNet sample was rejected"
    for ep in eps:
        assert ep.meta["subtype"].startswith("partnet:StorageFurniture")
        assert check_episode(ep) == []
        ph = ep.meta["physics"]
        idx = np.nonzero(ep.point_part == ph["moving_part_id"])[0]
        rel = ep.tracks[:, idx].astype(np.float64) - np.asarray(ph["joint_anchor_world"])
        axis = np.asarray(ph["joint_axis_world"])
        along = rel @ axis
        if ph["joint_type"] == "revolute":
            radial = np.linalg.norm(rel - along[..., None] * axis, axis=-1)
            assert np.abs(radial - radial[:1]).max() < 1e-5
        else:
            np.testing.assert_allclose(along[-1] - along[0], ph["q_target"] - ph["q_start"],
                                       atol=1e-5)


def test_broken_partnet_folder_says_what_is_wrong(partnet_root, tmp_path):
    import shutil

    bad = tmp_path / "root" / "1"
    shutil.copytree(partnet_root / "40147", bad)
    (bad / "textured_objs" / "original-2.obj").unlink()
    with pytest.raises(ValueError, match="link_1 refers to missing"):
        load_partnet(bad)
    with pytest.raises(ValueError, match="no <id>/mobility.urdf"):
        find_objects(tmp_path / "root" / "1" / "textured_objs")


# --- a fixture whose links hold several meshes, most of them not convex ----------------


@pytest.fixture(scope="module")
def nonconvex_root(tmp_path_factory):
    from tests.factories import write_partnet_nonconvex_fixture

    return write_partnet_nonconvex_fixture(tmp_path_factory.mktemp("partnet-nc"))


def _obj(root, k: int):
    import trimesh

    return trimesh.load(str(root / "7310" / "textured_objs" / f"original-{k}.obj"), force="mesh")


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    """URDF's roll-pitch-yaw: Rz(y) Ry(p) Rx(r)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("xyz", [r, p, y]).as_matrix()


def test_links_with_several_nonconvex_meshes_load_whole(nonconvex_root):
    import trimesh

    from tests.factories import NONCONVEX_LINKS

    spec = load_partnet(nonconvex_root / "7310", up="z")
    parts = {p.name: p for p in spec.parts}
    assert sorted(parts) == ["door", "tray"]
    assert (parts["door"].joint_type, parts["tray"].joint_type) == ("hinge", "slide")
    s = 1 / 0.63  # the base (shell and gallery) is 0.63 tall and centred in x, y already
    o = {k: np.asarray(_obj(nonconvex_root, k).vertices) for k in range(1, 8)}
    expected = {
        "body": [o[1], o[2] + [0, 0, 0.6]],
        "door": [o[3] + [0.01, -0.2, 0.3], o[4] @ _rpy(0, 1.5707963, 0).T + [0.03, -0.34, 0.3]],
        "tray": [o[5] + [-0.15, 0, 0.04], o[6] + [0.02, 0, 0.04], o[7] + [0.005, 0.1, 0.04]],
    }
    meshes = {"body": spec.base_mesh, "door": parts["door"].mesh, "tray": parts["tray"].mesh}
    for link, files in NONCONVEX_LINKS.items():
        v, f, uv = meshes[link]
        faces = sum(len(_obj(nonconvex_root, k).faces) for k in files)
        assert f.shape == (faces, 3) and uv.shape == (faces, 3, 2)
        np.testing.assert_allclose(v, np.concatenate(expected[link]) * s, atol=1e-9)
        assert not trimesh.Trimesh(v, f, process=False).is_convex, link
    np.testing.assert_allclose(parts["door"].joint_pos, np.array([0.2, 0.2, 0.02]) * s)
    np.testing.assert_allclose(parts["tray"].range, (0.0, 0.2 * s))
    assert parts["door"].pieces == [] and spec.base == []  # drawn only: no collision


def _distance_to_triangles(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance of each point (P, 3) to the nearest triangle (F, 3, 3) whose plane it
    projects into (inf where it projects into none): small = on the surface."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    rel = points[:, None] - a[None]  # (P, F, 3)
    h = np.einsum("pfd,fd->pf", rel, n)
    q = rel - h[..., None] * n[None]
    e0, e1 = b - a, c - a
    d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    d20, d21 = np.einsum("pfd,fd->pf", q, e0), np.einsum("pfd,fd->pf", q, e1)
    den = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / den
    w = (d00 * d21 - d01 * d20) / den
    inside = (v >= -1e-6) & (w >= -1e-6) & (v + w <= 1 + 1e-6)
    return np.where(inside, np.abs(h), np.inf).min(axis=1)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * angle).as_matrix()


def test_nonconvex_episode_tracks_follow_the_links(nonconvex_root):
    """Both joints' episodes: the moving part's tracks are the commanded rigid motion
    of its frame-0 points, every other point stays put, base points lie on the base's
    (non-convex) surface."""
    from generators.mathutil import smoothstep

    T = 6
    cfg = from_dict(ArticulatedConfig, {
        "partnet_root": str(nonconvex_root), "partnet_up": "z", "num_frames": T,
        "min_moving_points": 10, "min_moving_flow_px": 1.0,
        "observer": {"camera": {"height": 64, "width": 64}, "gates": {"min_points": 40}}})
    found: dict[str, object] = {}
    for seed in range(80):
        try:
            ep = GENERATOR.generate(cfg, seed=seed, episode_id=f"nc{seed}")
        except Rejected:
            continue
        found.setdefault(ep.meta["physics"]["joint_type"], ep)
        if len(found) == 2:
            break
    assert sorted(found) == ["prismatic", "revolute"]
    spec = load_partnet(nonconvex_root / "7310", up="z")
    for kind, ep in found.items():
        ph = ep.meta["physics"]
        N = ep.dims["N"]
        assert ep.tracks.shape == (T, N, 3) and ep.point_part.shape == (N,)
        assert check_episode(ep) == []
        mover = ph["moving_part_id"]
        assert ph["moving_part"] == {"revolute": "door", "prismatic": "tray"}[kind]
        assert {0, mover} <= set(np.unique(ep.point_part).tolist())
        idx = np.nonzero(ep.point_part == mover)[0]
        q = ph["q_start"] + (ph["q_target"] - ph["q_start"]) * smoothstep(np.linspace(0, 1, T))
        axis, anchor = np.asarray(ph["joint_axis_world"]), np.asarray(ph["joint_anchor_world"])
        p0 = ep.tracks[0, idx].astype(np.float64)
        for t in range(T):
            if kind == "revolute":
                want = (p0 - anchor) @ _rotation(axis, q[t] - q[0]).T + anchor
            else:
                want = p0 + (q[t] - q[0]) * axis
            np.testing.assert_allclose(ep.tracks[t, idx], want, atol=2e-5)
        still = ep.tracks[:, ep.point_part != mover].astype(np.float64)
        assert np.abs(still - still[:1]).max() < 1e-5
        # the base's points on its surface: yaw and scale as recorded
        c, s_ = np.cos(ph["yaw_rad"]), np.sin(ph["yaw_rad"])
        Rz = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
        v, f, _ = spec.base_mesh
        tri = (v * ph["scale"] @ Rz.T)[f]
        on_base = ep.tracks[0, ep.point_part == 0].astype(np.float64)
        assert len(on_base) >= 10
        assert np.quantile(_distance_to_triangles(on_base, tri), 0.99) < 1e-4
