"""The cloth strain gate with ``strain_outside_grip`` measures the cloth, not the gripper's
point load: edges in a held grasp's grip zone are left out of the 99th percentile while the
gripper holds; elsewhere, and after a release, every edge counts. The default gate counts
every edge (generators/cloth/quality.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from generators.cloth.actions import ActionPlan
from generators.cloth.config import ClothConfig
from generators.cloth.garments import GarmentConfig, make_garment
from generators.cloth.quality import (
    GRIP_ZONE_RADII,
    check_gates,
    gate_figures,
    grip_zone_edges,
    mesh_edges,
)
from generators.cloth.recording import ClothRecording
from pz_dataset.errors import Rejected

T = 4


@pytest.fixture(scope="module")
def towel():
    return make_garment("towel", GarmentConfig(target_vertices=300), np.random.default_rng(3))


def _flat(g) -> np.ndarray:
    """The flat towel 1 cm up, as T frames."""
    v = g.vertices.copy()
    v[:, 2] = 0.01
    return np.repeat(v[None], T, axis=0)


def _stretched(g, mask_vertices: np.ndarray, factor: float) -> np.ndarray:
    """The flat towel 1 cm up, with the edges among ``mask_vertices`` stretched by
    ``factor``: those vertices are moved away from their centroid."""
    v = _flat(g)[0]
    c = v[mask_vertices].mean(axis=0)
    v[mask_vertices] = c + (v[mask_vertices] - c) * factor
    return np.repeat(v[None], T, axis=0)


def _rec(g, frames, grasp, release_s=np.inf):
    plan = ActionPlan("lift" if np.isinf(release_s) else "drop", np.asarray([grasp]),
                      (np.asarray([grasp]),), frames[0, [grasp]], (frames[0, [grasp]],),
                      duration_s=0.3, release_s=release_s, params={"lift_offset": [0, 0, .1]})
    return ClothRecording(frames, plan, None, max_speed=0.0, grasp_error=0.0)


def _near(g, grasp, radius):
    return np.nonzero(np.linalg.norm(g.vertices - g.vertices[grasp], axis=1) <= radius)[0]


def test_the_grip_zone_is_the_edges_near_a_grasp_on_the_rest_pattern(towel):
    edges = mesh_edges(towel.faces)
    grasp = int(np.argmin(towel.vertices[:, 0] + towel.vertices[:, 1]))  # a corner
    zone = grip_zone_edges(towel.vertices, edges, np.asarray([grasp]), 0.02)
    length = np.median(np.linalg.norm(towel.vertices[edges[:, 0]]
                                      - towel.vertices[edges[:, 1]], axis=1))
    reach = GRIP_ZONE_RADII * max(0.02, length)
    d = np.linalg.norm(towel.vertices - towel.vertices[grasp], axis=1)
    assert zone.any() and zone.sum() < 0.1 * len(edges)
    assert (np.minimum(d[edges[zone, 0]], d[edges[zone, 1]]) <= reach).all()
    assert (np.minimum(d[edges[~zone, 0]], d[edges[~zone, 1]]) > reach).all()
    assert not grip_zone_edges(towel.vertices, edges, np.zeros(0, np.int64), 0.02).any()


def test_strain_at_a_held_grasp_is_not_the_cloth_overstretching(towel):
    config = ClothConfig()
    grasp = int(np.argmin(towel.vertices[:, 0] + towel.vertices[:, 1]))
    # a 30 % stretch of the edges around the grasp only, > max_strain
    frames = _stretched(towel, _near(towel, grasp, 0.06), 1.3)
    figures = gate_figures(config, towel, _rec(towel, frames, grasp))
    assert figures["strain_max"] > config.max_strain
    assert figures["strain_p99_outside_grip"] < 0.01
    q = check_gates(config, towel, _rec(towel, frames, grasp), strain_outside_grip=True)
    assert q["strain_p99"] == pytest.approx(figures["strain_p99_outside_grip"])
    keyed = dataclasses.replace(config, strain_outside_grip=True)  # the config key: the same
    assert check_gates(keyed, towel, _rec(towel, frames, grasp)) == q
    # the default gate counts every edge: rejected
    with pytest.raises(Rejected) as err:
        check_gates(config, towel, _rec(towel, frames, grasp))
    assert err.value.reason == "strain"
    assert figures["strain_p99"] > config.max_strain
    # after a release the same strain is the cloth's own: rejected
    with pytest.raises(Rejected) as err:
        check_gates(config, towel, _rec(towel, frames, grasp, release_s=0.05),
                    strain_outside_grip=True)
    assert err.value.reason == "strain"


def test_overstretch_away_from_the_grasp_is_still_rejected(towel):
    config = ClothConfig()
    grasp = int(np.argmin(towel.vertices[:, 0] + towel.vertices[:, 1]))
    far = int(np.argmax(towel.vertices[:, 0] + towel.vertices[:, 1]))
    frames = _stretched(towel, _near(towel, far, 0.08), 1.3)
    with pytest.raises(Rejected) as err:
        check_gates(config, towel, _rec(towel, frames, grasp), strain_outside_grip=True)
    assert err.value.reason == "strain"


def test_strain_outside_grip_is_a_config_key_left_out_of_the_meta_at_its_default():
    from generators.cloth import ClothConfig
    from pz_dataset.config import load_config, to_dict

    assert "strain_outside_grip" not in to_dict(ClothConfig())
    on = load_config(ClothConfig, overrides=["strain_outside_grip=true"])
    assert on.strain_outside_grip is True and to_dict(on)["strain_outside_grip"] is True


def test_a_frame_at_equilibrium_short_of_its_pose_is_a_lost_grasp(towel):
    """A static frame whose residual is within the tolerance but whose grippers stopped
    short (the global solve's IPC contact) is rejected for the grasp, with the distance,
    not as 'not at equilibrium'; a frame over the tolerance still is."""
    from generators.cloth.equilibrium import Equilibrium

    cfg = ClothConfig(action_mode="static_equilibrium")
    frames = _flat(towel)
    short = Equilibrium(40, 0.001, 0.0005, False, grasp_error_m=0.2)
    rec = dataclasses.replace(_rec(towel, frames, 0), grasp_error=0.2,
                              equilibrium=(Equilibrium(5, 0.0, 0.0, True),) * 2 + (short,) * 2)
    with pytest.raises(Rejected, match="frame 2: the held particles stopped 200.0 mm") as err:
        check_gates(cfg, towel, rec)
    assert err.value.reason == "grasp_lost"
    stalled = Equilibrium(60, 3.5, 1.0, False, grasp_error_m=0.0)
    rec = dataclasses.replace(rec, grasp_error=0.0, equilibrium=(stalled,) * T)
    with pytest.raises(Rejected, match="frame 0 not at equilibrium") as err:
        check_gates(cfg, towel, rec)
    assert err.value.reason == "equilibrium"
