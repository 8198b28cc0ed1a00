"""``pz partnet check DIR`` on objects in the PartNet layout, one per verdict
(tests/factories.py ``write_partnet_objects``)."""

from __future__ import annotations

import argparse
import json

import pytest

from generators.articulated.check import check_partnet
from generators.articulated.command import register
from pz_dataset.cli import run_command
from tests.factories import PARTNET_OBJECTS, write_partnet_objects


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return write_partnet_objects(tmp_path_factory.mktemp("all"))



def test_check_says_which_objects_are_usable_and_why_not(root):
    report = check_partnet(root, up="z")
    assert {o.object_id: o.reason for o in report.objects} == PARTNET_OBJECTS
    by_id = {o.object_id: o for o in report.objects}
    assert by_id["100"].notes == ("some_textures",) and by_id["101"].notes == ("no_textures",)
    assert by_id["100"].joints == {"prismatic": 1, "revolute": 1}
    assert "declares a DTD" in by_id["205"].message
    assert report.usable == 4 and report.reasons()["no_movable_joint"] == 2


def _pz_partnet(*argv: str) -> int:
    parser = argparse.ArgumentParser(prog="pz")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["partnet", "check", *argv])
    return run_command(args.func, args)


def test_check_command_json_and_exit_status(root, tmp_path, capsys, caplog):
    assert _pz_partnet(str(root), "--up", "z", "--json") == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["objects"], out["usable"], out["unusable"]) == (11, 4, 7)
    assert out["reasons"]["unsafe_urdf"] == 1 and out["notes"] == {"no_textures": 3,
                                                                     "some_textures": 1}
    assert _pz_partnet(str(root), "--up", "z") == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1].startswith("4 of 11 objects usable; unusable: bad_urdf 1")
    assert any(ln.startswith("204: unusable, degenerate_size") for ln in lines)
    broken = write_partnet_objects(tmp_path / "broken", names=("201", "204"))
    assert _pz_partnet(str(broken), "--up", "z") == 1  # nothing usable
    assert _pz_partnet(str(tmp_path / "nowhere")) == 2
    assert "nowhere is not a folder" in caplog.text


def test_files_outside_the_object_folder_or_through_links_are_refused(tmp_path, capsys):
    """A copy is untrusted: nothing is read outside an object's folder, and no link is
    followed (an object folder, a mesh, an image)."""
    import numpy as np
    from PIL import Image

    root = write_partnet_objects(tmp_path / "root", names=("100", "101", "102"))
    secret = tmp_path / "secret.png"
    Image.fromarray(np.zeros((4, 4, 3), dtype=np.uint8)).save(secret)
    (tmp_path / "outside.obj").write_text((root / "101" / "textured_objs" / "door.obj")
                                          .read_text())
    urdf = root / "101" / "mobility.urdf"  # a mesh named outside the object's folder
    urdf.write_text(urdf.read_text().replace("textured_objs/door.obj", "../../outside.obj"))
    door = root / "102" / "textured_objs" / "panel.obj"  # a mesh that is a link
    door.unlink()
    door.symlink_to(tmp_path / "outside.obj")
    mtl = root / "100" / "textured_objs" / "body.mtl"  # an image named outside the folder
    mtl.write_text(mtl.read_text().replace("../images/texture_0.png", "../../../secret.png"))
    (root / "linked").symlink_to(root / "100", target_is_directory=True)
    (root / "bad\x1bname").mkdir()
    report = {o.object_id: o for o in check_partnet(root, up="z").objects}
    assert (report["101"].reason, report["102"].reason) == ("bad_urdf", "bad_urdf")
    assert "lies outside" in report["101"].message and "link" in report["102"].message
    assert report["linked"].reason == "link"
    # the image outside is refused unread: the body keeps its mtl's plain Kd colour
    from generators.articulated.partnet import load_partnet

    assert report["100"].usable
    assert load_partnet(root / "100", up="z").looks == {"image": 0, "colour": 2, "none": 1}
    assert _pz_partnet(str(root), "--up", "z") == 0
    out = capsys.readouterr().out
    assert "bad?name: unusable, no_urdf" in out and "\x1b" not in out
