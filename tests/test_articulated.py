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


def test_same_seed_same_episode():
    a = _generate(["cabinet"], start=7)
    cfg = from_dict(ArticulatedConfig, {**SMALL, "families": ["cabinet"]})
    b = GENERATOR.generate(cfg, seed=a.meta["seed"], episode_id=a.episode_id)
    assert a.equals(b)


def test_every_config_key_is_documented():
    from pathlib import Path

    from pz_dataset.config import describe

    doc = (Path(__file__).resolve().parents[1] / "docs" / "generators.md").read_text()
    for key, default, _ in describe(ArticulatedConfig):
        assert f"| `{key}` | `{default}` |" in doc, key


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
                                "invisible_motion"}
            continue
        ok += 1
        assert np.isfinite(ep.tracks).all() and ep.dims["N"] >= 40
    assert ok >= 2
