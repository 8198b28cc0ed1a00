"""pz_dataset.files: the one atomic writer, and the one config-file reader."""
from __future__ import annotations

import pytest

from pz_dataset.config import ConfigError, read_config_file
from pz_dataset.files import TMP_PREFIX, atomic_path, write_bytes_atomic, write_text_atomic


def test_write_text_atomic_replaces_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "sub" / "a.json"
    write_text_atomic(p, "old")
    assert write_text_atomic(p, "néw", fsync=True) == p
    assert p.read_text(encoding="utf-8") == "néw"
    assert sorted(x.name for x in p.parent.iterdir()) == ["a.json"]


def test_failed_write_keeps_the_old_file(tmp_path):
    p = tmp_path / "a.bin"
    write_bytes_atomic(p, b"old")
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(p) as tmp:
            assert tmp.name.startswith(TMP_PREFIX) and tmp.suffix == ".bin"
            tmp.write_bytes(b"half")
            raise RuntimeError("boom")
    assert p.read_bytes() == b"old"
    assert [x.name for x in tmp_path.iterdir()] == ["a.bin"]


def test_writer_that_writes_nothing_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="produced no file"):
        with atomic_path(tmp_path / "x.png"):
            pass
    assert list(tmp_path.iterdir()) == []


def test_read_config_file_toml_json_and_errors(tmp_path):
    (tmp_path / "a.toml").write_text("x = 1\n[s]\ny = 'z'\n")
    (tmp_path / "a.json").write_text('{"x": 2}')
    (tmp_path / "bad.toml").write_text("x = \n")
    assert read_config_file(tmp_path / "a.toml") == {"x": 1, "s": {"y": "z"}}
    assert read_config_file(str(tmp_path / "a.json")) == {"x": 2}
    with pytest.raises(ConfigError, match="bad.toml is not valid toml"):
        read_config_file(tmp_path / "bad.toml")
    with pytest.raises(ConfigError, match="cannot read config file"):
        read_config_file(tmp_path / "missing.toml")
