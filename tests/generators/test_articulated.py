"""The articulated generator: joint kinematics, rigidity, every family, determinism."""

import numpy as np
import pytest

from generators.articulated import GENERATOR, ArticulatedConfig
from generators.articulated.families import FAMILIES
from generators.registry import Rejected
from pz_dataset.config import from_dict
from pz_dataset.validate import check_episode

SMALL = {"observer": {"camera": {"height": 64, "width": 64}, "gates": {"min_points": 40}},
         "min_moving_points": 15, "min_moving_flow_px": 1.0}


def _generate(families=None, start=0, tries=40, **kw):
    cfg = from_dict(ArticulatedConfig, {**SMALL, **kw,
                                        **({"families": families} if families else {})})
    for seed in range(start, start + tries):
        try:
            return GENERATOR.generate(cfg, seed=seed, episode_id=f"a{seed}")
        except Rejected:
            continue
    raise AssertionError(f"every seed rejected for {families}")


def _parts(ep):
    return {int(k): np.nonzero(ep.point_part == k)[0] for k in np.unique(ep.point_part)}


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_makes_valid_episodes(family):
    for start in (0, 50):
        ep = _generate([family], start=start)
        assert ep.meta["subtype"] == family and ep.meta["category"] == "articulated"
        assert check_episode(ep) == []
        assert ep.actuators.shape == (ep.dims["T"], 1, 8)


def _joint_case(kind):
    fams = {"prismatic": ["table", "sliding_window"], "revolute": ["room_door", "laptop"]}[kind]
    for start in range(0, 400, 40):
        ep = _generate(fams, start=start)
        if ep.meta["physics"]["joint_type"] == kind:
            return ep
    raise AssertionError(f"no {kind} episode")


def test_parts_move_rigidly_and_the_base_stays_put():
    ep = _joint_case("revolute")
    mover = ep.meta["physics"]["moving_part_id"]
    for k, idx in _parts(ep).items():
        p = ep.tracks[:, idx[:120]].astype(np.float64)
        d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
        assert np.abs(d - d[0]).max() < 1e-4
        if k != mover:
            assert np.abs(p - p[:1]).max() < 1e-5


def test_prismatic_part_moves_along_its_axis_by_the_commanded_distance():
    ep = _joint_case("prismatic")
    ph = ep.meta["physics"]
    idx = _parts(ep)[ph["moving_part_id"]]
    disp = (ep.tracks[-1, idx] - ep.tracks[0, idx]).astype(np.float64)
    axis = np.asarray(ph["joint_axis_world"])
    np.testing.assert_allclose(disp, np.outer(np.ones(len(idx)),
                                              axis * (ph["q_target"] - ph["q_start"])), atol=1e-5)


def test_revolute_part_points_move_on_circles_about_the_axis():
    ep = _joint_case("revolute")
    ph = ep.meta["physics"]
    idx = _parts(ep)[ph["moving_part_id"]]
    axis = np.asarray(ph["joint_axis_world"])
    anchor = np.asarray(ph["joint_anchor_world"])
    rel = ep.tracks[:, idx].astype(np.float64) - anchor
    along = rel @ axis
    radial = np.linalg.norm(rel - along[..., None] * axis, axis=-1)
    assert np.abs(along - along[:1]).max() < 1e-5
    assert np.abs(radial - radial[:1]).max() < 1e-5
    a0, a1 = rel[0] - along[0][:, None] * axis, rel[-1] - along[-1][:, None] * axis
    cos = np.einsum("nd,nd->n", a0, a1) / np.maximum(radial[0] * radial[-1], 1e-9)
    expected = np.cos(ph["q_target"] - ph["q_start"])
    np.testing.assert_allclose(cos[radial[0] > 0.05], expected, atol=1e-4)


def test_gripper_follows_the_handle():
    ep = _joint_case("revolute")
    a = ep.actuators[:, 0]
    np.testing.assert_allclose(np.linalg.norm(a[:, 3:7], axis=-1), 1.0, atol=1e-6)
    assert np.linalg.norm(a[-1, :3] - a[0, :3]) > 0.01


@pytest.mark.parametrize("family", ["cabinet", "kettle", "desk_lamp"])
def test_same_seed_same_episode(family):
    a = _generate([family], start=7)
    cfg = from_dict(ArticulatedConfig, {**SMALL, "families": [family]})
    b = GENERATOR.generate(cfg, seed=a.meta["seed"], episode_id=a.episode_id)
    assert a.equals(b)


def test_contact_sheet_command(tmp_path):
    import subprocess
    import sys

    from PIL import Image

    out = tmp_path / "sheet.png"
    r = subprocess.run([sys.executable, "-m", "pz_dataset.cli", "sheet", "articulated",
                        "--out", str(out), "--set", 'families=["laptop", "chest", "faucet"]',
                        "--set", "observer.camera.height=48", "--set", "observer.camera.width=48",
                        "--set", "observer.gates.min_points=20", "--set", "min_moving_points=5",
                        "--columns", "2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    im = np.asarray(Image.open(out))
    assert im.shape == (2 * 48, 2 * 96, 3)
    assert im[:48, :96].std() > 5 and (im[48:, 96:] == 0).all()  # 3 tiles in a 2x2 grid


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_many_seeds_build_compile_and_render(family):
    """Eight seeds per family: each gives a valid episode or a counted rejection, no error."""
    cfg = from_dict(ArticulatedConfig, {**SMALL, "families": [family]})
    ok = 0
    for seed in range(100, 108):
        try:
            ep = GENERATOR.generate(cfg, seed=seed, episode_id=f"m{seed}")
        except Rejected as r:
            assert r.reason in {"no_motion", "left_view", "too_few_points", "moving_part_hidden",
                                "invisible_motion", "parts_collide"}
            continue
        ok += 1
        assert np.isfinite(ep.tracks).all() and ep.dims["N"] >= 40
    assert ok >= 2


# --- geometry: what is drawn, what collides ---------------------------------------------


def test_at_least_18_families_each_listed_in_the_docs_with_its_joints():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "generators.md").read_text()
    assert len(FAMILIES) >= 18
    for name in FAMILIES:
        assert f"| `{name}` |" in doc, name


def _bodies(spec):
    return [("base", spec.base)] + [(p.name, p.pieces) for p in spec.parts]


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_collision_geometry_covers_what_is_drawn(family):
    """Every drawn vertex of every part lies in one of the part's collision pieces
    (primitives, convex hulls, or the convex pieces of a non-convex shape)."""
    from generators.articulated.pieces import part_mesh

    for seed in range(3):
        spec = FAMILIES[family](np.random.default_rng(seed))
        for name, pieces in _bodies(spec):
            assert any(p.collides for p in pieces), name
            v, f, uv = part_mesh(pieces)
            assert f.max() < len(v) and uv.shape == (len(f), 3, 2)
            hit = np.zeros(len(v), dtype=bool)
            for p in pieces:
                if p.collides:
                    hit |= p.inside(v, 5e-4)
            assert hit.all(), f"{family} seed {seed} {name}: {(~hit).sum()} vertices uncovered"


def test_non_convex_shapes_are_decomposed_and_keep_their_hollows():
    """A tube, an arc and a ring are drawn as one non-convex mesh (whose convex hull,
    which MuJoCo would collide, fills the hollow) and collide as convex pieces that
    leave the hollow free."""
    import trimesh

    from generators.articulated import pieces as pc

    shapes = {"tube": (pc.tube(0.1, 0.11, 0.0, 0.2), [0, 0, 0.1]),
              "arc": (pc.arc([0, 0, 0], 0.06, 0.008, 0.0, np.pi, (0, 1, 0), (1, 0, 0)),
                      [0.02, 0, 0]),
              "ring": (pc.ring([0, 0, 0], 0.1, 0.01), [0, 0, 0])}
    for name, (pieces, hollow) in shapes.items():
        [drawn] = [p for p in pieces if p.visible]
        assert drawn.kind == "visual" and not drawn.collides
        v, f = drawn.mesh()
        assert not trimesh.Trimesh(v, f).is_convex, name
        assert pc.hull(v).inside(np.array([hollow]), 0.0)[0], name  # what MuJoCo would fill
        colliders = [p for p in pieces if p.collides]
        assert colliders and all(p.kind in ("box", "capsule") for p in colliders)
        assert not any(p.inside(np.array([hollow]), 0.0)[0] for p in colliders), name
        assert np.any([p.inside(v, 1e-6) for p in colliders], axis=0).all(), name


def test_the_model_holds_only_primitive_or_convex_mesh_geoms_and_the_floor():
    import mujoco

    from generators.articulated import build_mjcf

    allowed = {mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_BOX,
               mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_CAPSULE,
               mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_MESH}
    for family, make in FAMILIES.items():
        spec = make(np.random.default_rng(0))
        model = mujoco.MjModel.from_xml_string(build_mjcf(spec, 1.0, 0.3))
        assert set(model.geom_type.tolist()) <= {int(g) for g in allowed}, family
        assert model.geom_type[0] == mujoco.mjtGeom.mjGEOM_PLANE
        want = sum(p.collides for _, pieces in _bodies(spec) for p in pieces)
        assert model.ngeom == want + 1, family
        touching = {p.name for p in spec.parts if p.touches_parent}
        assert model.nexclude == len(touching), family


def _slider(direction: float):
    """A 0.2 m cube and a 0.1 m block beside its +x face that slides along
    ``direction`` x: into the cube (-1) or away from it (+1)."""
    from generators.articulated import pieces as pc
    from generators.articulated.spec import ArticulatedSpec, PartSpec

    block = PartSpec("block", [pc.box([0.05, 0.05, 0.05], [0.05, 0, 0])], "slide",
                     np.array([0.1, 0.0, 0.1]), np.array([direction, 0.0, 0.0]), (0.0, 0.08),
                     np.array([0.1, 0.0, 0.0]))
    return ArticulatedSpec("slider", [pc.box([0.1, 0.1, 0.1], [0, 0, 0.1])], [block])


def test_parts_that_pass_through_each_other_are_rejected():
    from generators.articulated.kinematics import record_kinematics
    from generators.articulated.sampling import ArticulatedObject

    cfg = from_dict(ArticulatedConfig, SMALL)
    kin = record_kinematics(cfg, ArticulatedObject(_slider(+1.0), "slider", 1.0, 0.0),
                            np.random.default_rng(0))
    assert kin.q_target != kin.q_start
    with pytest.raises(Rejected) as err:
        record_kinematics(cfg, ArticulatedObject(_slider(-1.0), "slider", 1.0, 0.0),
                          np.random.default_rng(0))
    assert err.value.reason == "parts_collide" and "base and block" in str(err.value)
    loose = from_dict(ArticulatedConfig, {**SMALL, "max_penetration_m": 0.1})
    record_kinematics(loose, ArticulatedObject(_slider(-1.0), "slider", 1.0, 0.0),
                      np.random.default_rng(0))


def test_nested_parts_move_with_their_parent():
    """A desk lamp's upper arm moving carries the forearm and the shade (its
    descendants) rigidly with it; the foot stays put."""
    cfg = from_dict(ArticulatedConfig, {**SMALL, "families": ["desk_lamp"]})
    for seed in range(200):
        try:
            ep = GENERATOR.generate(cfg, seed=seed, episode_id=f"l{seed}")
        except Rejected:
            continue
        if ep.meta["physics"]["moving_part"] == "arm1":
            break
    else:
        raise AssertionError("no desk lamp episode moves its upper arm")
    parts = _parts(ep)
    assert sorted(parts) == [0, 1, 2, 3]  # foot, upper arm, forearm, shade
    assert np.abs(ep.tracks[:, parts[0]] - ep.tracks[:1, parts[0]]).max() < 1e-5
    arm = np.concatenate([parts[1][:60], parts[2][:60], parts[3][:60]])
    p = ep.tracks[:, arm].astype(np.float64)
    d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1)
    assert np.abs(d - d[0]).max() < 1e-4  # one rigid body
    for k in (2, 3):
        moved = ep.tracks[-1, parts[k]] - ep.tracks[0, parts[k]]
        assert np.linalg.norm(moved, axis=-1).max() > 0.01


def test_bad_pieces_say_what_is_wrong():
    from generators.articulated import pieces as pc

    with pytest.raises(ValueError, match="piece kind must be one of"):
        pc.Piece("torus")
    with pytest.raises(ValueError, match="not convex and cannot collide"):
        pc.Piece("visual", points=np.zeros((3, 3)), faces=np.zeros((1, 3), dtype=int))
    with pytest.raises(ValueError, match="a hull piece needs its points"):
        pc.Piece("hull")
    big = pc.capsule(0.01, [0, 0, 0], [0, 0, 0.2]).scaled(2.0)
    assert big.size == pytest.approx((0.02, 0.2)) and big.pos == pytest.approx((0, 0, 0.2))


def test_a_joint_plan_moves_the_mover_far_enough_from_start_to_target():
    from generators.articulated.sampling import sample_joint_plan

    ranges = np.array([[0.0, 1.5], [-0.2, 0.3], [0.0, 0.4]])
    for seed in range(20):
        plan = sample_joint_plan(ranges, 1, 7, 0.6, np.random.default_rng(seed))
        assert plan.path.shape == (7,) and plan.q_fixed.shape == (3,)
        assert plan.path[0] == plan.q_start and plan.path[-1] == pytest.approx(plan.q_target)
        assert abs(plan.q_target - plan.q_start) >= 0.6 * 0.5
        assert np.all(np.diff(plan.path) * np.sign(plan.q_target - plan.q_start) >= 0)
        assert ((ranges[:, 0] <= plan.q_fixed) & (plan.q_fixed <= ranges[:, 1])).all()
