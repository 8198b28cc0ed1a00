"""The one factory of test inputs: small real datasets and PartNet-Mobility objects.

Every test that needs a dataset makes it here (``make_dataset``, ``small_config``, the
session fixtures of ``tests/conftest.py`` call them) with the test-scene generator: real
rendering, tiny images. ``write_partnet_fixture``, ``write_partnet_nonconvex_fixture`` and
``write_partnet_objects`` write PartNet-Mobility objects in the dataset's folder layout.
``scene_results`` assembles a results dict from given per-scene errors (``PAIRED_MDE``:
three entries whose intervals and shared ranks the table and board tests check).
"""

from __future__ import annotations

import json
from pathlib import Path

from generators.runner import generate_dataset
from generators.test_scene import GENERATOR, TestSceneConfig
from pz_dataset.config import deep_merge, from_dict

#: A small, fast test-scene config (real rendering, tiny images).
SMALL = {"num_frames": 6,
         "observer": {"camera": {"height": 48, "width": 64}, "gates": {"min_points": 50}}}


def small_config(**overrides) -> TestSceneConfig:
    """SMALL with overrides; nested sections (``observer``) merge key by key."""
    data = json.loads(json.dumps(SMALL))
    return from_dict(TestSceneConfig, deep_merge(data, overrides))


def camera(**kw) -> dict:
    """Observer overrides for the camera section."""
    return {"observer": {"camera": kw}}


def make_dataset(path: Path, *, num_episodes: int = 6, seed: int = 0,
                 episodes_per_shard: int = 3, **config) -> Path:
    generate_dataset(GENERATOR, small_config(**config), str(path), num_episodes=num_episodes,
                     seed=seed, episodes_per_shard=episodes_per_shard, progress=False)
    return path


#: make_dataset's arguments for :func:`loader_dir` (tools/checksums/loader.py makes it too)
LOADER_DATASET = dict(num_episodes=5, seed=3, num_frames=10, size_m=[0.35, 0.45],
                      observer={"camera": {"height": 64, "width": 64, "distance_m": [0.8, 1.0]},
                                "gates": {"min_points": 300}})


URDF = """<?xml version="1.0"?>
<robot name="fixture">
  <link name="base"/>
  <link name="link_0">
    <visual><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/original-1.obj"/>
    </geometry></visual>
  </link>
  <link name="link_1">
    <visual><origin xyz="0 0.25 -0.2"/><geometry><mesh filename="textured_objs/original-2.obj"/>
    </geometry></visual>
  </link>
  <link name="link_2">
    <visual><origin xyz="-0.2 0 0"/><geometry><mesh filename="textured_objs/original-3.obj"/>
    </geometry></visual>
  </link>
  <joint name="joint_0" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/><parent link="base"/><child link="link_0"/>
  </joint>
  <joint name="joint_1" type="revolute">
    <origin xyz="0.32 0 0.21" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <parent link="link_0"/><child link="link_1"/><limit lower="0" upper="1.5"/>
  </joint>
  <joint name="joint_2" type="prismatic">
    <origin xyz="0.12 0.8 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <parent link="link_0"/><child link="link_2"/><limit lower="0" upper="0.3"/>
  </joint>
</robot>
"""


def write_partnet_fixture(root: Path) -> Path:
    """One y-up object under ``root/40147``: a cabinet body, a door (revolute) and a
    drawer (prismatic). Returns ``root``."""
    import trimesh

    obj = root / "40147"
    (obj / "textured_objs").mkdir(parents=True)
    trimesh.creation.box(extents=[0.6, 1.0, 0.4]).apply_translation([0, 0.5, 0]).export(
        obj / "textured_objs" / "original-1.obj")
    trimesh.creation.box(extents=[0.02, 0.5, 0.4]).export(
        obj / "textured_objs" / "original-2.obj")
    trimesh.creation.box(extents=[0.4, 0.15, 0.36]).export(
        obj / "textured_objs" / "original-3.obj")
    (obj / "mobility.urdf").write_text(URDF)
    (obj / "meta.json").write_text(json.dumps({"model_cat": "StorageFurniture"}))
    return root


NONCONVEX_URDF = """<?xml version="1.0"?>
<robot name="nonconvex">
  <link name="base"/>
  <link name="body">
    <visual><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/original-1.obj"/>
    </geometry></visual>
    <visual><origin xyz="0 0 0.6"/><geometry><mesh filename="textured_objs/original-2.obj"/>
    </geometry></visual>
  </link>
  <link name="door">
    <visual><origin xyz="0.01 -0.2 0.3"/><geometry>
      <mesh filename="textured_objs/original-3.obj"/></geometry></visual>
    <visual><origin xyz="0.03 -0.34 0.3" rpy="0 1.5707963 0"/><geometry>
      <mesh filename="textured_objs/original-4.obj"/></geometry></visual>
  </link>
  <link name="tray">
    <visual><origin xyz="-0.15 0 0.04"/><geometry>
      <mesh filename="textured_objs/original-5.obj"/></geometry></visual>
    <visual><origin xyz="0.02 0 0.04"/><geometry>
      <mesh filename="textured_objs/original-6.obj"/></geometry></visual>
  </link>
  <link name="tray_label">
    <visual><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/original-7.obj"/>
    </geometry></visual>
  </link>
  <joint name="joint_0" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/><parent link="base"/><child link="body"/>
  </joint>
  <joint name="joint_1" type="revolute">
    <origin xyz="0.2 0.2 0.02" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <parent link="body"/><child link="door"/><limit lower="0" upper="1.6"/>
  </joint>
  <joint name="joint_2" type="prismatic">
    <origin xyz="0.2 0 0.66" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <parent link="body"/><child link="tray"/><limit lower="0" upper="0.2"/>
  </joint>
  <joint name="joint_3" type="fixed">
    <origin xyz="0.005 0.1 0.04" rpy="0 0 0"/><parent link="tray"/><child link="tray_label"/>
  </joint>
</robot>
"""

#: the OBJ files (numbers) drawn by each moving part and the base, fixed links merged
NONCONVEX_LINKS = {"body": (1, 2), "door": (3, 4), "tray": (5, 6, 7)}


def _concatenate(meshes):
    import trimesh

    return trimesh.util.concatenate(meshes)


def nonconvex_meshes() -> dict[int, object]:
    """The fixture's OBJ meshes by file number (trimesh), before their URDF origins.

    1: an open-front cabinet shell (five boxes in one file, not convex); 2: a round
    gallery on top (an annulus, not convex); 3: the door panel; 4: an arched handle
    (a torus, not convex); 5: an open tray (four boxes, not convex); 6: a knob
    (a sphere); 7: a label plate on the tray (a thin box, joined by a fixed joint).
    """
    import trimesh

    box = trimesh.creation.box

    def at(m, xyz):
        return m.apply_translation(xyz)

    shell = _concatenate([at(box([0.02, 0.4, 0.6]), [-0.19, 0, 0.3]),
                          at(box([0.4, 0.02, 0.6]), [0, -0.19, 0.3]),
                          at(box([0.4, 0.02, 0.6]), [0, 0.19, 0.3]),
                          at(box([0.4, 0.4, 0.02]), [0, 0, 0.01]),
                          at(box([0.4, 0.4, 0.02]), [0, 0, 0.59])])
    gallery = trimesh.creation.annulus(r_min=0.15, r_max=0.18, height=0.06, sections=24)
    ring = trimesh.creation.torus(major_radius=0.05, minor_radius=0.008, major_sections=24,
                                  minor_sections=8)
    tray = _concatenate([at(box([0.3, 0.3, 0.01]), [0, 0, -0.035]),
                         at(box([0.3, 0.01, 0.08]), [0, -0.145, 0]),
                         at(box([0.3, 0.01, 0.08]), [0, 0.145, 0]),
                         at(box([0.01, 0.3, 0.08]), [-0.145, 0, 0])])
    return {1: shell, 2: gallery, 3: box([0.02, 0.4, 0.56]), 4: ring, 5: tray,
            6: trimesh.creation.icosphere(subdivisions=1, radius=0.02),
            7: box([0.005, 0.1, 0.03])}


def write_partnet_nonconvex_fixture(root: Path) -> Path:
    """One z-up object under ``root/7310`` whose links hold several visual meshes,
    most of them not convex: a cabinet shell with a round gallery (the base), a door
    with a ring handle (revolute) and an open tray with a knob and, on a fixed
    joint, a label (prismatic). Returns ``root``."""
    obj = root / "7310"
    (obj / "textured_objs").mkdir(parents=True)
    for k, mesh in nonconvex_meshes().items():
        mesh.export(obj / "textured_objs" / f"original-{k}.obj")
    (obj / "mobility.urdf").write_text(NONCONVEX_URDF)
    (obj / "meta.json").write_text(json.dumps({"model_cat": "StorageFurniture"}))
    return root


# --- z-up objects in the PartNet layout, one per case ``pz partnet check`` tells apart ------

#: the colours of the textured object's files: the body's map_Kd image (a 4 x 4 of this
#: colour), the door's plain Kd
TEXTURE_RGB = (230, 20, 20)
DOOR_KD = (0.1, 0.6, 0.2)


def _obj_text(mesh, *, uv: bool = False, mtl: str | None = None) -> str:
    """OBJ text of a trimesh mesh, with per-vertex uv (its x, z spread over [0, 1]) and
    a material library when asked."""
    import numpy as np

    v = np.asarray(mesh.vertices)
    lines = [f"mtllib {mtl}", "usemtl m0"] if mtl else []
    lines += [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v]
    if uv:
        span = np.ptp(v, axis=0) + 1e-9
        t = (v - v.min(axis=0)) / span
        lines += [f"vt {a:.6f} {c:.6f}" for a, _, c in t]
        lines += [f"f {i + 1}/{i + 1} {j + 1}/{j + 1} {k + 1}/{k + 1}" for i, j, k in mesh.faces]
    else:
        lines += [f"f {i + 1} {j + 1} {k + 1}" for i, j, k in mesh.faces]
    return "\n".join(lines) + "\n"


def _box(extents, low):
    """A box of ``extents`` whose lowest corner is ``low``."""
    import numpy as np
    import trimesh

    e = np.asarray(extents, dtype=float)
    return trimesh.creation.box(extents=e).apply_translation(np.asarray(low) + e / 2)


def _urdf(links: dict[str, list[str]], joints: list[str]) -> str:
    body = "".join(
        f'<link name="{name}">' + "".join(
            f'<visual><origin xyz="0 0 0"/><geometry><mesh filename="textured_objs/{f}"/>'
            "</geometry></visual>" for f in files) + "</link>" for name, files in links.items())
    return f'<?xml version="1.0"?><robot name="fixture">{body}{"".join(joints)}</robot>'


def _joint(name: str, kind: str, child: str, xyz="0 0 0", axis="0 0 1", limit=None,
           parent: str = "body") -> str:
    lim = f'<limit lower="{limit[0]}" upper="{limit[1]}"/>' if limit else ""
    return (f'<joint name="{name}" type="{kind}"><origin xyz="{xyz}" rpy="0 0 0"/>'
            f'<axis xyz="{axis}"/><parent link="{parent}"/><child link="{child}"/>{lim}</joint>')


#: every object ``write_partnet_objects`` can write, and what ``pz partnet check`` says
#: about it: None for usable, else the reason
PARTNET_OBJECTS = {"100": None, "101": None, "102": None, "103": None, "200": "no_urdf",
                   "201": "bad_urdf", "202": "missing_mesh", "203": "no_movable_joint",
                   "204": "degenerate_size", "205": "unsafe_urdf", "206": "no_movable_joint"}


def write_partnet_objects(root: Path, names=tuple(PARTNET_OBJECTS)) -> Path:
    """Objects in the PartNet layout (z up, base 1 unit tall) under ``root``. Returns ``root``.

    - 100: a cabinet whose body has its own texture (an mtl's map_Kd image in
      ``images/``, uv in the OBJ), a door (revolute, hinged at its edge, plain mtl
      colour) and a drawer (prismatic, inside the body when closed; no material);
    - 101: the same body with a door hinged through its middle: opening it swings
      half of it into the body (every motion collides);
    - 102: a front panel that slides 1.5 % of the height (seen to move too little);
    - 103: a cap on a helper link without visuals: the helper slides up (prismatic),
      the cap turns on it (continuous), PartNet-Mobility's way of screwing a lid;
    - 200: no mobility.urdf; 201: an unparsable URDF; 202: a mesh file missing;
      203: only a continuous joint and a revolute one without range; 204: a flat
      base (no height); 205: a URDF with an entity declaration; 206: a revolute
      joint of 1 degree only.
    """
    import numpy as np
    from PIL import Image

    body = _box([0.6, 0.8, 1.0], [-0.3, -0.4, 0.0])
    for name in names:
        obj = root / name
        (obj / "textured_objs").mkdir(parents=True)
        files: dict[str, str] = {"body.obj": _obj_text(body)}
        links = {"body": ["body.obj"]}
        joints: list[str] = []
        if name in ("100", "101"):
            if name == "100":
                (obj / "images").mkdir()
                Image.fromarray(np.full((4, 4, 3), TEXTURE_RGB, dtype=np.uint8)).save(
                    obj / "images" / "texture_0.png")
                files["body.obj"] = _obj_text(body, uv=True, mtl="body.mtl")
                files["body.mtl"] = "newmtl m0\nKd 1 1 1\nmap_Kd ../images/texture_0.png\n"
                door = _box([0.02, 0.4, 0.9], [0.0, -0.4, 0.05])
                files["door.obj"] = _obj_text(door, mtl="door.mtl")
                files["door.mtl"] = "newmtl m0\nKd {} {} {}\n".format(*DOOR_KD)
                files["drawer.obj"] = _obj_text(_box([0.3, 0.3, 0.2], [-0.3, -0.15, 0.0]))
                links |= {"door": ["door.obj"], "drawer": ["drawer.obj"]}
                joints += [_joint("joint_0", "revolute", "door", "0.3 0.4 0", "0 0 1", (0, 1.5)),
                           _joint("joint_1", "prismatic", "drawer", "0.3 -0.2 0.3", "1 0 0",
                                  (0, 0.25))]
            else:
                files["door.obj"] = _obj_text(_box([0.02, 0.4, 0.8], [-0.01, -0.2, 0.1]))
                links["door"] = ["door.obj"]
                joints.append(_joint("joint_0", "revolute", "door", "0.31 0 0", "0 0 1",
                                     (0, 1.5)))
        elif name == "102":
            files["panel.obj"] = _obj_text(_box([0.02, 0.7, 0.9], [0.0, -0.35, 0.05]))
            links["panel"] = ["panel.obj"]
            joints.append(_joint("joint_0", "prismatic", "panel", "0.3 0 0", "1 0 0",
                                 (0, 0.015)))
        elif name == "103":
            files["cap.obj"] = _obj_text(_box([0.2, 0.2, 0.05], [-0.1, -0.1, 0.0]))
            links |= {"helper": [], "cap": ["cap.obj"]}
            joints += [_joint("joint_0", "prismatic", "helper", "0 0 1", "0 0 1", (0, 0.1)),
                       _joint("joint_1", "continuous", "cap", "0 0 0", "0 0 1",
                              parent="helper")]
        elif name in ("202", "203", "205", "206"):
            files["knob.obj"] = _obj_text(_box([0.05, 0.05, 0.05], [0.0, -0.025, -0.025]))
            links["knob"] = ["knob.obj"]
            kind, limit = {"202": ("revolute", (0, 1)), "203": ("continuous", None),
                           "205": ("revolute", (0, 1)),
                           "206": ("revolute", (0, float(np.deg2rad(1.0))))}[name]
            joints.append(_joint("joint_0", kind, "knob", "0.3 0 0.5", "1 0 0", limit))
            if name == "203":
                files["lid.obj"] = _obj_text(_box([0.6, 0.8, 0.02], [-0.3, -0.4, 0.0]))
                links["lid"] = ["lid.obj"]
                joints.append(_joint("joint_1", "revolute", "lid", "0 0 1", "0 1 0", (0.5, 0.5)))
            if name == "202":
                del files["knob.obj"]
        elif name == "204":
            import trimesh

            flat = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
                                   [[0, 1, 2], [1, 3, 2]], process=False)
            files["body.obj"] = _obj_text(flat)
            files["lid.obj"] = _obj_text(flat)
            links["lid"] = ["lid.obj"]
            joints.append(_joint("joint_0", "revolute", "lid", "0 0 0", "0 1 0", (0, 1)))
        for fname, text in files.items():
            (obj / "textured_objs" / fname).write_text(text)
        urdf = _urdf(links, joints)
        if name == "201":
            urdf = urdf[:-20]
        if name == "205":
            urdf = urdf.replace('<?xml version="1.0"?>', '<?xml version="1.0"?><!DOCTYPE r '
                                '[<!ENTITY a "aaaa">]>')
        if name != "200":
            (obj / "mobility.urdf").write_text(urdf)
        (obj / "meta.json").write_text(json.dumps({"model_cat": "StorageFurniture"}))
    return root


def lifted_towel_config(*, target_vertices: int, **kw):
    """A cloth config in ``action_mode="static_equilibrium"``: a 0.3 m square towel on a
    grippy table (friction 1), lifted by one corner gripper without drift, no pre-fold
    and no crumpling; ``kw`` overrides or adds config keys (frames, solver, the lift)."""
    from generators.cloth import ClothConfig
    from generators.cloth.garments import GarmentConfig

    kw = {"prefold_probability": 0.0, "action_mode": "static_equilibrium",
          "subtypes": ("towel",), "actions": ("lift",), "two_grasp_probability": 0.0,
          "grasp_modes": ("corner",), "lift_drift_m": (0.0, 0.0),
          "crumple_probability": 0.0, "friction": (1.0, 1.0), **kw}
    cfg = ClothConfig(**kw)
    cfg.garment = GarmentConfig(target_vertices=target_vertices, towel_width_m=(0.3, 0.3),
                                towel_aspect=(1.0, 1.0))
    return cfg


#: per-scene MDE [m] of three entries on six scenes: "bee" is "ay" plus differences of
#: mean +0.01 m whose paired interval holds 0; "cee" is "ay" plus 1 m on every scene
PAIRED_MDE = {"ay": [0.10, 0.20, 0.15, 0.30, 0.12, 0.18]}
PAIRED_MDE["bee"] = [a + d for a, d in zip(PAIRED_MDE["ay"], [0.05, -0.03] * 3, strict=True)]
PAIRED_MDE["cee"] = [a + 1.0 for a in PAIRED_MDE["ay"]]


def scene_results(name: str, mde: list[float], category: str = "rigid",
                  ids: list[str] | None = None) -> dict:
    """A results dict as ``benchmarks.harness.assemble_results`` makes it, from per-scene
    MDE [m] (S = 1 sample; MSE, CD and EMD set to twice the MDE); episode ids
    ``ep0``, ``ep1``, ... unless given."""
    from benchmarks.harness import assemble_results

    ids = ids or [f"ep{k}" for k in range(len(mde))]
    scenes = [{"episode_id": e, "category": category, "subtype": None, "num_points": 8,
               "errors": {"mse": [2 * v], "mde": [v], "chamfer": [2 * v], "emd": [2 * v]},
               "medoid": {"mse": 2 * v, "mde": v, "chamfer": 2 * v, "emd": 2 * v},
               "curves": {}} for e, v in zip(ids, mde, strict=True)]
    return assemble_results(scenes, model=name)
