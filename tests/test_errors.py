"""One error root (issue 29, item 5): every exception class of the library packages
derives from PZError, and one table gives the ``pz`` commands' exit codes."""

from __future__ import annotations

import argparse
import ast
import builtins
import logging
from pathlib import Path

import pytest

from benchmarks.splits import SplitFileError, SplitMismatchError
from benchmarks.submission import SubmissionError
from generators.runner import ConfigMismatchError
from pz_dataset.cli import run_command
from pz_dataset.cli_common import OutPathError
from pz_dataset.config import ConfigError
from pz_dataset.errors import (
    EXIT_ERROR,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    ConflictError,
    DatasetFormatError,
    FormatError,
    PZError,
    Rejected,
    UntrustedInputError,
    UsageError,
    WriterLockedError,
    exit_code,
)
from pz_dataset.schema import SchemaError
from pz_dataset.untrusted import MalformedJSON

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pz_dataset", "generators", "benchmarks", "baselines", "reference_model", "pz_train")
_BUILTIN_EXCEPTIONS = {n for n, v in vars(builtins).items()
                       if isinstance(v, type) and issubclass(v, BaseException)}


def _classes(sources: dict[str, str]) -> dict[str, list[str]]:
    """Class name (``where:Name``) -> the last name of each of its bases."""
    out: dict[str, list[str]] = {}
    for where, text in sources.items():
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ClassDef):
                out[f"{where}:{node.name}"] = [ast.unparse(b).rsplit(".", 1)[-1]
                                               for b in node.bases]
    return out


def _exceptions_outside_root(sources: dict[str, str]) -> tuple[set[str], set[str]]:
    """The exception classes defined in ``sources`` (by their bases, resolved by name),
    and those among them that do not derive from PZError."""
    classes = _classes(sources)
    by_name: dict[str, list[list[str]]] = {}
    for key, bases in classes.items():
        by_name.setdefault(key.rsplit(":", 1)[1], []).append(bases)

    def derives(name: str, roots: set[str], seen: frozenset[str] = frozenset()) -> bool:
        if name in roots:
            return True
        if name in seen:
            return False
        return any(derives(b, roots, seen | {name}) for bases in by_name.get(name, [])
                   for b in bases)

    found = {k for k, bases in classes.items()
             if any(derives(b, _BUILTIN_EXCEPTIONS) for b in bases)}
    outside = {k for k in found if not k.endswith(":PZError")
               and not any(derives(b, {"PZError"}) for b in classes[k])}
    return found, outside


def test_every_library_exception_derives_from_pzerror():
    sources = {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8")
               for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}
    found, outside = _exceptions_outside_root(sources)
    assert len(found) > 40  # the walk sees the classes (about 45 today)
    assert outside == set(), f"exception classes outside PZError: {sorted(outside)}"


def test_the_walk_finds_a_class_outside_the_root():
    found, outside = _exceptions_outside_root({
        "a.py": "class PZError(Exception): ...\nclass Kind(PZError): ...\n"
                "class Leaf(Kind, ValueError): ...\nclass Stray(ValueError): ...\n"
                "class Child(Stray): ...\nclass NotAnError: ...\n"})
    assert found == {"a.py:PZError", "a.py:Kind", "a.py:Leaf", "a.py:Stray", "a.py:Child"}
    assert outside == {"a.py:Stray", "a.py:Child"}


def test_the_kinds_keep_the_builtin_bases_callers_catch():
    assert issubclass(ConfigError, UsageError) and issubclass(ConfigError, ValueError)
    assert issubclass(OutPathError, UsageError) and issubclass(OutPathError, ValueError)
    assert issubclass(MalformedJSON, UntrustedInputError) and issubclass(MalformedJSON,
                                                                         ValueError)
    assert issubclass(SchemaError, FormatError) and issubclass(SchemaError, ValueError)
    assert issubclass(DatasetFormatError, FormatError) and issubclass(DatasetFormatError,
                                                                      RuntimeError)
    assert issubclass(WriterLockedError, ConflictError) and issubclass(WriterLockedError,
                                                                       RuntimeError)
    assert issubclass(Rejected, PZError) and Rejected("nan", "x").reason == "nan"


@pytest.mark.parametrize(("cls", "code"), [
    (UsageError, EXIT_USAGE),
    (ConfigError, EXIT_USAGE),
    (OutPathError, EXIT_USAGE),
    (ConfigMismatchError, EXIT_USAGE),  # a resume refused
    (SplitMismatchError, EXIT_USAGE),
    (DatasetFormatError, EXIT_ERROR),
    (WriterLockedError, EXIT_ERROR),
    (SubmissionError, EXIT_ERROR),  # (pz bench reports it as a usage error)
    (SplitFileError, EXIT_ERROR),
    (Rejected, EXIT_ERROR),
    (ValueError, EXIT_ERROR),
    (OSError, EXIT_ERROR),
    (KeyError, EXIT_ERROR),
    (ImportError, EXIT_ERROR),
    (KeyboardInterrupt, EXIT_INTERRUPTED),
    (TypeError, None),  # a bug: its traceback is shown
    (SystemExit, None),
])
def test_exit_code_table(cls, code):
    assert exit_code(cls.__new__(cls)) == code  # (some need arguments; the class decides)


def _raising(exc: BaseException):
    def func(args: argparse.Namespace) -> int:
        raise exc
    return func


def test_run_command_maps_and_logs_one_line(caplog, capsys):
    args = argparse.Namespace()
    with caplog.at_level(logging.ERROR, logger="pz"):
        assert run_command(_raising(UsageError("--limit: must be >= 1")), args) == 2
        assert run_command(_raising(KeyError("no episode 'x'")), args) == 1
        assert run_command(_raising(KeyboardInterrupt()), args) == 130
        assert run_command(lambda a: None, args) == 0
        assert run_command(lambda a: 1, args) == 1
    assert [r.getMessage() for r in caplog.records] == [
        "--limit: must be >= 1", "no episode 'x'", "interrupted"]
    with pytest.raises(TypeError):
        run_command(_raising(TypeError("a bug")), args)
    assert capsys.readouterr().out == ""
