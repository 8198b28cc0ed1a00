"""Drawing an articulated scene: the object, then per pose attempt the joints' values.

Every draw comes from the episode's ``rng``, in this order: the object
(:func:`sample_object`), the moving joint (:func:`sample_mover`, once the model
knows its joints), the joint values of each pose attempt (:func:`sample_joint_plan`),
then the textures (``generator.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from generators.articulated.config import ArticulatedConfig
from generators.articulated.families import FAMILIES
from generators.articulated.partnet import PartnetError, find_objects, load_partnet
from generators.articulated.spec import ArticulatedSpec
from generators.mathutil import smoothstep
from pz_dataset.errors import Rejected

__all__ = ["ArticulatedObject", "JointPlan", "sample_joint_plan", "sample_mover",
           "sample_object"]


@dataclass(frozen=True)
class ArticulatedObject:
    """The sampled object: its spec and how it stands."""

    spec: ArticulatedSpec
    #: the family's name, or the PartNet-Mobility subtype (``partnet:<cat>:<id>``)
    family: str
    #: uniform scale of the spec's lengths
    scale: float
    #: turn of the base about z [rad]; the front (+x) faces this way
    yaw: float


@dataclass(frozen=True)
class JointPlan:
    """The joint values of one pose attempt."""

    #: every joint's value while it stands still, (J,) [rad or m]
    q_fixed: np.ndarray
    #: the moving joint's start and target values
    q_start: float
    q_target: float
    #: the moving joint's value per frame, a smoothstep from start to target, (T,)
    path: np.ndarray


def sample_object(config: ArticulatedConfig, rng: np.random.Generator) -> ArticulatedObject:
    """A procedural family's object, or a PartNet-Mobility one (``source`` partnet,
    with ``partnet.probability``), its scale and yaw.

    Raises:
        Rejected: ``partnet_unusable``, the drawn PartNet-Mobility object cannot be
            used (``pz partnet check`` lists which and why).
    """
    family = str(rng.choice(list(config.families)))
    partnet = config.partnet_settings()
    if partnet is not None and rng.random() < partnet.probability:
        found = find_objects(partnet.root)
        folder = found[int(rng.integers(len(found)))]
        try:
            spec = load_partnet(folder, up=partnet.up)
        except PartnetError as exc:
            raise Rejected("partnet_unusable", f"{exc.code}: {exc}") from exc
        family = spec.family
        scale = float(rng.uniform(*partnet.height_m))
    else:
        spec = FAMILIES[family](rng)
        scale = float(rng.uniform(*config.scale))
    return ArticulatedObject(spec, family, scale, float(rng.uniform(0, 2 * np.pi)))


def sample_mover(movable: list[int], rng: np.random.Generator) -> int:
    """The one joint that moves, drawn uniformly from ``movable`` (the indices of the
    revolute and prismatic joints with a usable range)."""
    return movable[int(rng.integers(len(movable)))]


def _fixed_value(joint_range: np.ndarray, rng: np.random.Generator) -> float:
    """A still joint's value: closed (0, or the limit nearest to it), anywhere in
    its range, or at its upper limit (fully open), each a third of the time."""
    lo, hi = float(joint_range[0]), float(joint_range[1])
    u = float(rng.uniform(lo, hi))
    return (min(max(0.0, lo), hi), u, hi)[int(rng.integers(3))]


def sample_joint_plan(joint_ranges: np.ndarray, mover: int, num_frames: int,
                      min_motion_fraction: float, rng: np.random.Generator) -> JointPlan:
    """Fixed values for every joint (``joint_ranges``: (J, 2), MuJoCo's ``jnt_range``)
    and the mover's start and target, at least ``min_motion_fraction`` of its range
    apart (100 tries, the last pair kept), joined by a smoothstep over the frames."""
    lo, hi = joint_ranges[mover]
    span = hi - lo
    q_fixed = np.array([_fixed_value(joint_ranges[j], rng) for j in range(len(joint_ranges))])
    for _ in range(100):
        qa, qb = rng.uniform(lo, hi, 2)
        if abs(qb - qa) >= min_motion_fraction * span:
            break
    path = qa + (qb - qa) * smoothstep(np.linspace(0.0, 1.0, num_frames))
    return JointPlan(q_fixed, float(qa), float(qb), path)
