"""The gen part's payload: a wheel repacked as a site tarball, split over calls, staged back."""

from __future__ import annotations

import json
import os
import tarfile
import zipfile

import pytest

from tools.gpu import gen


def _wheel(path, files):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return path


#: incompressible: the tarball stays larger than a piece
BIG = os.urandom(300_000)


def _files():
    big = BIG
    record = "pkg/__init__.py,,\npkg/bin/core.so,,\npkg/bin/cpu.so,,\npkg-1.0.dist-info/RECORD,,\n"
    return {"pkg/__init__.py": b"X = 1\n", "pkg/bin/core.so": big,
            "pkg/bin/cpu.so": b"cpu" * 1000, "pkg-1.0.dist-info/RECORD": record.encode()}


def test_wheel_to_site_tar_drops_files_and_record_lines(tmp_path):
    whl = _wheel(tmp_path / "pkg-1.0-py3-none-any.whl", _files())
    info = gen.wheel_to_site_tar(whl, tmp_path / "site.tar.xz", ("pkg/bin/cpu.so",))
    assert info["dropped"] == ["pkg/bin/cpu.so"]
    with tarfile.open(tmp_path / "site.tar.xz", "r:xz") as tar:
        names = tar.getnames()
        record = tar.extractfile("pkg-1.0.dist-info/RECORD").read().decode()
        assert tar.extractfile("pkg/bin/core.so").read() == _files()["pkg/bin/core.so"]
    assert "pkg/bin/cpu.so" not in names and "pkg/__init__.py" in names
    assert "cpu.so" not in record and "core.so" in record
    # the same wheel gives the same bytes
    gen.wheel_to_site_tar(whl, tmp_path / "again.tar.xz", ("pkg/bin/cpu.so",))
    assert (tmp_path / "again.tar.xz").read_bytes() == (tmp_path / "site.tar.xz").read_bytes()
    with pytest.raises(ValueError, match="not in the wheel"):
        gen.wheel_to_site_tar(whl, tmp_path / "x.tar.xz", ("pkg/none.so",))


def test_split_file_pieces_join_back(tmp_path):
    src = tmp_path / "blob"
    src.write_bytes(os.urandom(10_000))
    pieces = gen.split_file(src, tmp_path / "p", 3000)
    assert [p["bytes"] for p in pieces] == [3000, 3000, 3000, 1000]
    assert b"".join((tmp_path / "p" / p["file"]).read_bytes() for p in pieces) == \
        src.read_bytes()
    exact = tmp_path / "exact"
    exact.write_bytes(b"a" * 3000)
    assert [p["bytes"] for p in gen.split_file(exact, tmp_path / "q", 3000)] == [3000]


def test_plan_calls_first_fit():
    assert gen.plan_calls([50, 40, 30, 10], 60) == [1, 2, 3, 1]
    with pytest.raises(ValueError, match="does not fit"):
        gen.plan_calls([61], 60)


def test_pack_and_stage_over_calls(tmp_path):
    whl = _wheel(tmp_path / "pkg-1.0-py3-none-any.whl", _files())
    site_tar = tmp_path / "pkg-1.0.site.tar.xz"
    gen.wheel_to_site_tar(whl, site_tar)
    other = _wheel(tmp_path / "dep-2.0-py3-none-any.whl", {"dep/__init__.py": b"Y = 2\n"})
    capacity = 200_000
    root = tmp_path / "gen"
    (root / "wheels").mkdir(parents=True)
    (root / "wheels" / "kept.whl").write_bytes(b"k")
    m = gen.pack_calls([{"path": site_tar, "kind": "site", "name": "pkg", "version": "1.0"},
                        {"path": other, "kind": "wheel", "name": "dep", "version": "2.0"}],
                       root, capacity, tmp_path / "work")
    assert m["calls"] >= 2
    assert (root / "wheels" / "kept.whl").is_file()  # only call folders are replaced
    calls = sorted(root.glob("call*"))
    assert len(calls) == m["calls"]
    for c in calls:  # every call within its capacity, each with the same manifest
        assert sum(p.stat().st_size + 4096 for p in c.iterdir() if p.name != gen.MANIFEST) \
            <= capacity
        assert json.loads((c / gen.MANIFEST).read_text()) == m

    stage, site, wheels = tmp_path / "stage", tmp_path / "site", tmp_path / "wheels"
    # a Warp kernel cache put into a call folder by hand is no piece: stage passes it over
    (calls[0] / gen.WARP_CACHE).write_bytes(b"not a piece")
    for c in calls[:-1]:
        assert gen.stage([c], stage, site, wheels) == gen.INCOMPLETE
    assert not site.exists()
    assert gen.stage([calls[-1]], stage, site, wheels) == 0
    assert (site / "pkg" / "bin" / "core.so").read_bytes() == _files()["pkg/bin/core.so"]
    assert (site / "pkg" / "bin" / "cpu.so").is_file()
    assert (wheels / other.name).read_bytes() == other.read_bytes()
    assert gen.stage([calls[-1]], stage, site, wheels) == 0  # done before: nothing to do

    # a damaged piece is refused
    piece = next(p for p in calls[0].iterdir() if p.name not in (gen.MANIFEST, gen.WARP_CACHE))
    piece.write_bytes(b"broken")
    assert gen.stage([calls[0]], tmp_path / "stage2", tmp_path / "site2",
                     tmp_path / "wheels2") == 1
