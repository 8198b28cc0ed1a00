"""Which objects of a local PartNet-Mobility copy the articulated generator can use.

:func:`check_partnet` loads every object folder under a root the way the generator
does (``partnet.load_partnet``: the same safe URDF reading, the same mesh files)
and says for each whether it is usable and, if not, why (a
:class:`~generators.articulated.partnet.PartnetError` code). ``pz partnet check``
prints the result.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from generators.articulated.partnet import PartnetError, load_partnet

__all__ = ["ObjectCheck", "PartnetCheck", "check_partnet"]


@dataclass(frozen=True)
class ObjectCheck:
    """One object folder's verdict."""

    #: the folder's name (the object id)
    object_id: str
    usable: bool
    #: why not (a ``PartnetError`` code, or ``link`` for a folder that is a link);
    #: None when usable
    reason: str | None = None
    #: the one-line message behind ``reason``
    message: str = ""
    #: usable, but worth knowing: ``no_textures`` (every mesh file without a look of its
    #: own: procedural textures), ``some_textures`` (some without)
    notes: tuple[str, ...] = ()
    #: the joints that may move, by type (``revolute``, ``prismatic``)
    joints: dict[str, int] = field(default_factory=dict)
    #: the object's category (meta.json's model_cat), when usable
    category: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"object_id": self.object_id, "usable": self.usable, "reason": self.reason,
                "message": self.message, "notes": list(self.notes), "joints": self.joints,
                "category": self.category}


@dataclass(frozen=True)
class PartnetCheck:
    """Every object folder's verdict, by object id, and the counts."""

    root: str
    objects: tuple[ObjectCheck, ...]

    @property
    def usable(self) -> int:
        return sum(o.usable for o in self.objects)

    def reasons(self) -> dict[str, int]:
        """Unusable objects by reason."""
        return dict(sorted(Counter(o.reason for o in self.objects if not o.usable).items()))

    def to_json(self) -> dict[str, Any]:
        return {"root": self.root, "objects": len(self.objects), "usable": self.usable,
                "unusable": len(self.objects) - self.usable, "reasons": self.reasons(),
                "notes": dict(sorted(Counter(n for o in self.objects for n in o.notes).items())),
                "by_object": [o.to_json() for o in self.objects]}


def check_object(folder: Path, *, up: str = "y") -> ObjectCheck:
    """The verdict on one object folder."""
    if folder.is_symlink():
        return ObjectCheck(folder.name, False, "link", f"{folder} is a link (not followed)")
    try:
        spec = load_partnet(folder, up=up)
    except PartnetError as exc:
        return ObjectCheck(folder.name, False, exc.code, str(exc))
    looks = spec.looks or {}
    own = looks.get("image", 0) + looks.get("colour", 0)
    notes = (("no_textures",) if own == 0 else ("some_textures",) if looks.get("none") else ())
    joints = Counter("revolute" if p.joint_type == "hinge" else "prismatic"
                     for p in spec.parts if p.movable)
    return ObjectCheck(folder.name, True, notes=notes, joints=dict(sorted(joints.items())),
                       category=spec.family.split(":")[1])


def check_partnet(root: str | Path, *, up: str = "y") -> PartnetCheck:
    """The verdict on every folder directly under ``root``, sorted by name.

    Raises:
        NotADirectoryError: ``root`` is not a folder.
    """
    base = Path(root)
    if not base.is_dir():
        raise NotADirectoryError(f"PartNet-Mobility root {base} is not a folder")
    folders = sorted((p for p in base.iterdir() if p.is_dir() or p.is_symlink()),
                     key=lambda p: p.name)
    return PartnetCheck(str(base), tuple(check_object(f, up=up) for f in folders))
