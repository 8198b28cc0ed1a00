"""A PartNet-Mobility object written in the dataset's folder layout (tests only)."""

from __future__ import annotations

import json
from pathlib import Path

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
