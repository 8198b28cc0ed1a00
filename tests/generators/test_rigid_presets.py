"""The rigid generator's presets: ``tabletop`` (the defaults) and ``kubric`` (Kubric's
MOVi scale), applied under the user's values, recorded, validated."""

from __future__ import annotations

import json

import numpy as np
import pytest

from generators.registry import Rejected
from generators.rigid import GENERATOR, RigidConfig
from generators.rigid.config import PRESETS
from pz_dataset.cli import main as pz
from pz_dataset.config import ConfigError, default_config, from_dict, load_config, to_dict
from pz_dataset.validate import check_episode

SMALL = {"observer": {"camera": {"height": 64, "width": 64}, "gates": {"min_points": 40}}}


def _config(**kw) -> RigidConfig:
    return from_dict(RigidConfig, json.loads(json.dumps({**SMALL, **kw})))


def _episodes(config, seeds, want):
    """The first ``want`` accepted episodes of ``seeds``."""
    out = []
    for seed in seeds:
        try:
            out.append(GENERATOR.generate(config, seed=seed, episode_id=f"r{seed}"))
        except Rejected:
            continue
        if len(out) == want:
            return out
    raise AssertionError(f"only {len(out)} of {want} episodes accepted")


def _final_displacement(ep) -> float:
    tracks = np.asarray(ep.tracks, dtype=np.float64)
    return float(np.linalg.norm(tracks[-1] - tracks[0], axis=-1).mean())


def test_the_kubric_preset_sets_movi_values_and_a_users_value_wins():
    cfg = load_config(RigidConfig, overrides=["preset=kubric"])
    assert cfg.preset == "kubric"
    assert cfg.size_m == (0.75, 3.0) and cfg.spawn_radius_m == 5.0 and cfg.fps == 12.0
    assert cfg.throw_box_mps == 4.0 and cfg.look_at_origin
    assert cfg.observer.camera.distance_m == (7.0, 9.0)
    assert cfg.observer.camera.fov_deg == (49.13, 49.13)
    assert cfg.observer.gates.max_speed_mps == 40.0
    assert cfg.num_frames == RigidConfig().num_frames  # T stays ours
    over = load_config(RigidConfig, overrides=[
        "preset=kubric", "size_m=[1.0, 2.0]", "observer.camera.distance_m=[5, 6]",
        "observer.camera.height=32"])
    assert over.size_m == (1.0, 2.0)
    assert over.observer.camera.distance_m == (5.0, 6.0)
    assert over.observer.camera.height == 32
    # the preset's other values of the same sections stay
    assert over.observer.camera.fov_deg == (49.13, 49.13) and over.spawn_radius_m == 5.0
    # what an episode records reads back to the same config
    assert from_dict(RigidConfig, to_dict(over)) == over
    assert to_dict(over)["preset"] == "kubric"


def test_an_unknown_preset_is_refused_naming_the_known_ones():
    with pytest.raises(ConfigError, match="unknown preset 'kubrik'.*tabletop, kubric"):
        load_config(RigidConfig, overrides=["preset=kubrik"])
    with pytest.raises(ConfigError, match="preset: expected a string"):
        load_config(RigidConfig, overrides=["preset=3"])
    with pytest.raises(ValueError, match="unknown preset 'x'"):
        RigidConfig(preset="x").validate()


def test_a_config_read_without_a_preset_is_kubric_and_records_it():
    read = from_dict(RigidConfig, {})
    assert read.preset == "kubric" and read.size_m == (0.75, 3.0) and read.look_at_origin
    assert load_config(RigidConfig) == read == default_config(RigidConfig)  # pz generate rigid
    assert to_dict(read)["preset"] == "kubric" and from_dict(RigidConfig, to_dict(read)) == read
    # the fields' defaults are the tabletop preset's, and a tabletop config says so
    d = to_dict(RigidConfig())
    assert d["preset"] == "tabletop" and from_dict(RigidConfig, d) == RigidConfig()
    assert not {"throw_box_mps", "look_at_origin"} & set(d)
    assert from_dict(RigidConfig, {"preset": "tabletop"}) == RigidConfig()
    assert PRESETS["tabletop"] == {}


def test_show_config_lists_the_presets_values(capsys):
    assert pz(["generate", "rigid", "--out", "unused", "--show-config",
               "--set", "preset=kubric", "--set", "fps=12"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["preset"] == "kubric" and shown["fps"] == 12.0
    assert shown["size_m"] == [0.75, 3.0]
    assert shown["observer"]["camera"]["distance_m"] == [7.0, 9.0]


def test_a_kubric_episode_is_valid_and_moves_at_movi_scale():
    seeds = range(40, 80)
    kubric = _episodes(_config(preset="kubric"), seeds, 4)
    tabletop = _episodes(_config(preset="tabletop"), seeds, 4)
    for ep in kubric:
        assert check_episode(ep) == []
        assert ep.meta["config"]["preset"] == "kubric"
        sizes = [2 * o["radius_m"] for o in ep.meta["physics"]["objects"]]
        assert max(sizes) > 0.75  # metre-sized objects (radius: the bounding sphere's)
    far = np.mean([_final_displacement(ep) for ep in kubric])
    near = np.mean([_final_displacement(ep) for ep in tabletop])
    # measured on these seeds: about 1.3 m against 0.35 m (kubric: 0.75 s, with static
    # objects' points among them; 5 m at 6 fps and no static objects)
    assert far > 0.9 and far > 3 * near, (far, near)


def test_a_kubric_episode_is_deterministic():
    cfg = _config(preset="kubric")
    a = _episodes(cfg, range(90, 120), 1)[0]
    b = GENERATOR.generate(cfg, seed=a.meta["seed"], episode_id=a.episode_id)
    assert a.equals(b)
