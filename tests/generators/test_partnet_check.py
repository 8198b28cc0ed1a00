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
