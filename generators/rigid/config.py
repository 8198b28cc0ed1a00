"""The rigid generator's config: how many objects, their shapes and materials, the
release, the integrator and the gates."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar

from generators.contract import GeneratorConfig
from generators.rigid.shapes import FAMILIES
from pz_dataset.config import (
    DISTRIBUTION,
    OMIT_DEFAULT,
    NonNegative,
    NonNegativeRange,
    Positive,
    PositiveRange,
    Probability,
)

__all__ = ["DEFAULT_PRESET", "PRESETS", "RigidConfig"]

#: Kubric's MOVi worker (google-research/kubric at 0ee21e2,
#: ``challenges/movi/movi_def_worker.py``, the worker of MOVi-D/E/F; "def:N" below is
#: its line N, "ab:N" a line of ``movi_ab_worker.py``, "scene:N" of
#: ``kubric/core/scene.py``, "objects:N" of ``kubric/core/objects.py``). Kubric's
#: units are SI (metres, seconds, kilograms; gravity -9.81 m/s^2), as ours.
_KUBRIC: dict[str, Any] = {
    # MOVi-D/E place 10-20 static distractors (def:39-42, 215-243: at rest
    # when the clip starts)
    # and 1-3 dynamic objects (def:43-46, 252-253), 23 at most; the paper keeps "up to 3
    # instead of 23". Ours: one tossed object and 0, 1 or 2 static ones, uniform (1 to 3
    # objects). Measured on tuning seeds 41000-41031 at 12 fps (docs/data.md gives the
    # page's own seeds): the static entry's MDE 252 cm [206, 299] and MSE / MDE^2 1.48,
    # against 366 cm [331, 401] and 1.09 with MOVi's 1-3 dynamic objects and no static
    # one; the paper's near-static row has 156 cm and 3.13 (about 2/3 of its points
    # still). The price: 47 % of seeds rejected (too few points, no motion seen) against 18 %
    "num_objects_probs": [1.0, 0.0, 0.0],
    "num_static_probs": [1 / 3, 1 / 3, 1 / 3],
    # STATIC_SPAWN_REGION: x, y in [-7, 7] m (def:30) holds MOVi's 10-20 of them; with
    # 0-2 ours lie in [-3.5, 3.5] m, inside the view at the origin (about +-3.7 m), so
    # that they are seen (rigid 2.2.0; 2.1.0 had MOVi's 7 m). On the floor, at rest.
    # The static entry's MDE with 3.5 m against 7 m, same seeds, 224 x 224: tuning seeds
    # 41000 on 193 cm [140, 250] against 252 [206, 299]; seeds 42000 on, not tuned on,
    # 225 [167, 285] against 278 [223, 335] (the paper: 155.7)
    "static_spawn_radius_m": 3.5,
    # 24 frames at 12 fps, 2 s (def:67-68); ours keeps T = num_frames = 10 consecutive
    # MOVi frames at its 12 fps: frames 0-9, the first 0.75 s (fps=6 takes every 2nd
    # frame, the first 1.5 s: the static entry's MDE 621 cm on the page's seeds with no
    # static objects). PyBullet steps at 240 Hz (scene:64-65); MuJoCo steps at 1200 Hz
    # here so that 1 / (fps x timestep) = 100 steps is whole
    "fps": 12.0,
    "timestep_s": 1 / 1200,
    # scale = U(0.75, 3.0), the object's largest extent in metres (def:258-259)
    "size_m": [0.75, 3.0],
    # GSO masses come with the assets (not in the worker); MOVi-A/B's KuBasic objects
    # weigh 2.7 (metal) and 1.1 (rubber) x size^3 (ab:140, 147): 1100 to 2700 kg/m^3
    "density": [1100.0, 2700.0],
    # friction: objects 0.5 (objects:188, the GSO objects' default), floor 0.3 (def:48,
    # 246); PyBullet multiplies the two (0.15 between object and floor), MuJoCo takes
    # the larger: 0.15 on both sides gives the same object-floor friction (object-object:
    # 0.15 here, 0.25 in MOVi)
    "friction": [0.15, 0.15],
    "floor_friction": [0.15, 0.15],
    # restitution: objects 0.5 (objects:189), floor 0.5 (def:49, 247), multiplied: 0.25.
    # A damped contact's restitution is exp(-z pi / sqrt(1 - z^2)) for damping ratio z:
    # 0.25 at z = 0.40
    "damping_ratio": [0.40, 0.40],
    # DYNAMIC_SPAWN_REGION: centres uniform in [-5, 5] x [-5, 5] x [1, 5] m (def:31, 262);
    # ours draws the lowest point's height: the centre's 1-5 m less about half the
    # extent (0.4-1.5 m)
    "spawn_radius_m": 5.0,
    "drop_height_m": [0.25, 4.0],
    # every dynamic object is tossed: velocity U((-4, -4, 0), (4, 4, 0)) minus (x, y, 0)
    # of its position (def:32, 264-265), no spin, no upward speed
    "throw_probability": 1.0,
    "throw_box_mps": 4.0,
    "throw_up_mps": [0.0, 0.0],
    "spin_radps": [0.0, 0.0],
    # the camera looks at the origin (def:170), not at the objects
    "look_at_origin": True,
    # contacts dip about impact speed (up to ~10 m/s) x two time constants (3.3 ms)
    "max_penetration_m": 0.05,
    # MOVi's dome floor is large; objects thrown at up to ~9 m/s slide far
    "floor_half_m": 25.0,
    "observer": {
        # camera position: uniform in the half-sphere shell of radii 7 and 9 m around the
        # origin, z > 0.1 of the unnormalized direction (def:168-169, randomness.py's
        # sample_point_in_half_sphere_shell); ours draws the elevation uniformly in degrees
        # (MOVi's direction is uniform on the upper half sphere: 30 deg median, 4 deg and
        # up). Focal length 35 mm on a 32 mm sensor (def:166): 2 atan(16 / 35) = 49.13
        # deg, square images; no principal point offset
        "camera": {"distance_m": [7.0, 9.0], "elevation_deg": [4.0, 85.0],
                   "look_at_jitter_m": 0.0, "fov_deg": [49.13, 49.13],
                   "principal_jitter_px": 0.0},
        # no table under 0.75-3 m objects (MOVi: the dome's floor)
        "surroundings": {"table_prob": 0.0},
        # falls from 5 m and tosses of up to ~9 m/s per axis: vertex speeds to ~20 m/s.
        # MOVi keeps objects that leave the view (it drops only those never seen,
        # def:292-298): no share of the points need be visible at the last frame
        "gates": {"max_speed_mps": 40.0, "min_visible_last": 0.0},
    },
}

#: ``preset`` name -> the values it sets (nested dicts for the observer's sections),
#: applied before the config file's and ``--set``'s values
#: (:func:`pz_dataset.config.from_dict`): ``kubric`` (the default of a config read from a
#: dict: the CLI, config files, the mix) follows Kubric's MOVi worker (``_KUBRIC`` above);
#: ``tabletop`` is the fields' defaults (tabletop drops and throws, 0.12-0.35 m objects, a
#: camera 0.9-1.5 m away)
PRESETS: dict[str, dict[str, Any]] = {"tabletop": {}, "kubric": _KUBRIC}
#: the preset of a config dict that names none (issue 31: the paper's rigid scenes are a
#: modified Kubric's)
DEFAULT_PRESET = "kubric"


@dataclass
class RigidConfig(GeneratorConfig):
    """Objects dropped or thrown onto a floor. Ranges are ``[low, high]``, uniform.

    The recording, ``num_frames / fps``, covers the fall, the impacts and the settling.
    ``preset`` picks a set of defaults (:data:`PRESETS`) when the config is read from
    a dict, a file or ``--set`` (:func:`pz_dataset.config.from_dict`), ``kubric`` when
    the dict names none (:data:`DEFAULT_PRESET`); a config built in Python gets the
    fields' defaults, which are the ``tabletop`` preset's, whatever ``preset`` says.
    """

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = PRESETS
    DEFAULT_PRESET: ClassVar[str] = DEFAULT_PRESET

    #: defaults to start from: "kubric" (the default when a config is read: Kubric's
    #: MOVi scenes, 0.75-3 m objects tossed at metres per second, a camera 7-9 m away) or
    #: "tabletop" (the fields' defaults: tabletop drops and throws); always recorded
    preset: str = "tabletop"

    #: probability of 1, 2 and 3 objects
    num_objects_probs: Annotated[tuple[float, float, float], DISTRIBUTION] = (0.4, 0.35, 0.25)
    #: probability of 0, 1 and 2 static objects besides them (Kubric MOVi's distractors:
    #: at rest on the floor in a stable pose at the start, placed before the others)
    num_static_probs: Annotated[tuple[float, float, float], DISTRIBUTION] = field(
        default=(1.0, 0.0, 0.0), metadata=OMIT_DEFAULT)
    #: static objects' positions lie within this distance of the center along x and along
    #: y (a square) [m]
    static_spawn_radius_m: NonNegative = field(default=7.0, metadata=OMIT_DEFAULT)
    #: shape families to draw from (box, cylinder, capsule, ellipsoid, hull, superquadric,
    #: compound)
    families: tuple[str, ...] = FAMILIES
    #: folder of OBJ/STL/GLB meshes to draw from as well ("" = none)
    mesh_folder: str = ""
    #: probability of a user mesh instead of a procedural shape, when mesh_folder is set
    mesh_probability: Probability = 0.5
    #: object extent [m]
    size_m: PositiveRange = (0.12, 0.35)
    #: density [kg/m^3]
    density: PositiveRange = (200.0, 2000.0)
    #: sliding friction coefficient (objects)
    friction: NonNegativeRange = (0.3, 1.0)
    #: sliding friction coefficient (floor)
    floor_friction: NonNegativeRange = (0.4, 1.0)
    #: contact damping ratio (MuJoCo solref); lower bounces more (restitution)
    damping_ratio: PositiveRange = (0.3, 1.0)
    #: height of the lowest point above the floor at release [m]
    drop_height_m: NonNegativeRange = (0.05, 0.5)
    #: probability that an object is thrown rather than dropped
    throw_probability: Probability = 0.5
    #: horizontal throw speed towards the scene center [m/s]
    throw_speed_mps: NonNegativeRange = (0.3, 1.5)
    #: when > 0, a thrown object's horizontal velocity is U(-a, a) per axis minus its
    #: release position x 1/s (Kubric MOVi's toss) instead of the aimed throw above [m/s]
    throw_box_mps: NonNegative = field(default=0.0, metadata=OMIT_DEFAULT)
    #: upward throw speed [m/s]
    throw_up_mps: NonNegativeRange = (0.0, 1.5)
    #: spin of thrown objects [rad/s]
    spin_radps: NonNegativeRange = (0.0, 8.0)
    #: release positions lie within this distance of the center along x and along y (a
    #: square) [m]
    spawn_radius_m: NonNegative = 0.3
    #: the camera looks at the origin (Kubric MOVi) instead of the objects' mean position
    look_at_origin: bool = field(default=False, metadata=OMIT_DEFAULT)
    #: MuJoCo time step [s]; contacts use a time constant of two steps
    timestep_s: float = 0.001
    #: deepest interpenetration allowed at a recorded frame [m] (soft contacts dip about
    #: impact speed x two time constants during an impact)
    max_penetration_m: NonNegative = 0.01
    #: half side of the floor square [m]
    floor_half_m: Positive = 3.0

    def validate(self) -> None:
        super().validate()
        if self.preset not in PRESETS:
            raise ValueError(f"unknown preset {self.preset!r}; known presets: "
                             f"{', '.join(PRESETS)}")
        bad = set(self.families) - set(FAMILIES)
        if bad or (not self.families and not self.mesh_folder):
            raise ValueError(f"families must be a subset of {list(FAMILIES)}, got "
                             f"{list(self.families)}")
        if not 0 < self.timestep_s <= 0.01:
            raise ValueError(f"timestep_s must lie in (0, 0.01], got {self.timestep_s}")
        if abs(round(1 / (self.fps * self.timestep_s)) * self.fps * self.timestep_s - 1) > 1e-6:
            raise ValueError("1 / (fps * timestep_s) must be a whole number of steps")
