"""The toolkit's errors: one root, :class:`PZError`, and a small taxonomy under it.

Every exception class the library packages define (``pz_dataset``, ``generators``,
``benchmarks``, ``baselines``, ``reference_model``, ``pz_train``) derives from
:class:`PZError` through one of these kinds (``tests/test_errors.py`` walks the
packages to hold it):

- :class:`UsageError`: an argument, option, config value or output path the
  caller gave is refused before anything is made (the ``pz`` commands exit 2);
- :class:`UntrustedInputError`: something read from a file that may be a
  stranger's (JSON, a name, a link, a compressed chunk, a predictions file) is
  outside what the toolkit accepts;
- :class:`FormatError`: a dataset, shard, episode or exchange file does not have
  the format it must have (schema, version, manifest, checksum);
- :class:`ConflictError`: the operation conflicts with the state of something
  else (another writer holds the folder, a resume with another config);
- :class:`ExportError`: an exporter cannot write what was asked;
- :class:`Rejected`: a generated sample failed a quality gate (not a failure of
  the run: the generator samples again);
- :class:`RunError`: a step of a run failed (a worker task, a model's weights, a
  checkpoint, a collected measurement).

The classes below every module that raises them (the dataset's format errors,
the writer's, ``Rejected``) live here; the others live beside their raisers and
derive from a kind here. Many also keep the builtin base they had before the
root existed (``ValueError``, ``RuntimeError``) as a second base, so code that
catches ``ValueError`` or ``RuntimeError`` catches them as before.

:func:`exit_code` is the one table from an exception to the ``pz`` commands'
exit code (docs/cli.md, "Exit codes"); :func:`pz_dataset.cli.main` applies it
to whatever a subcommand raises.

This module imports nothing of the toolkit, so that any module can import it.
"""

from __future__ import annotations

__all__ = [
    "EXIT_ERROR", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_USAGE", "ChecksumMismatchError",
    "ConflictError", "DatasetFormatError", "ExportError", "FormatError",
    "FormatVersionError", "PZError", "Rejected", "RunError", "ShardError",
    "UnsafeFolderError", "UntrustedInputError", "UsageError", "WriterLockedError",
    "exit_code",
]


class PZError(Exception):
    """The root of every error the toolkit defines."""


# -- the kinds --------------------------------------------------------------------------------

class UsageError(PZError):
    """An argument, option, config value or output path the caller gave is refused,
    before anything is created."""


class UntrustedInputError(PZError, ValueError):
    """Something read from an untrusted file is outside what the toolkit accepts."""


class FormatError(PZError):
    """A dataset, shard, episode or exchange file is not in the format it must be."""


class ConflictError(PZError):
    """The operation conflicts with the state of something else."""


class ExportError(PZError):
    """An exporter cannot write what was asked."""


class RunError(PZError):
    """A step of a run failed."""


class Rejected(PZError):
    """A sample failed a quality gate; ``reason`` is a short key counted in logs and info."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


# -- a dataset's format (pz_dataset.io) -------------------------------------------------------

class FormatVersionError(FormatError, RuntimeError):
    """The dataset was written in a format major version this package cannot read."""


class DatasetFormatError(FormatError, RuntimeError):
    """The info file or the manifest is missing or malformed."""


class ShardError(FormatError, RuntimeError):
    """A shard (or an MCAP episode file) or one of its episodes cannot be read."""

    def __init__(self, shard: str, episode_id: str | None, reason: str):
        self.shard = shard
        self.episode_id = episode_id
        where = f"shard {shard}" + (f", episode {episode_id}" if episode_id else "")
        super().__init__(f"{where}: {reason}")


class ChecksumMismatchError(FormatError, RuntimeError):
    """An episode's content is not the content its checksum says (nothing was committed)."""


class UnsafeFolderError(DatasetFormatError):
    """A dataset folder holds a symbolic link (or a special file) where a writer would
    follow it: the lock file, ``shards/``, a shard or an episode group."""


class WriterLockedError(ConflictError, RuntimeError):
    """Another writer holds the dataset folder."""


# -- exit codes -------------------------------------------------------------------------------

EXIT_OK = 0
#: a failed check, a failed episode, or an error while running
EXIT_ERROR = 1
#: a usage error, found before anything is created
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

#: the exit code of an exception, by the first class in this order it is an instance of
_EXIT_CODES: tuple[tuple[type[BaseException], int], ...] = (
    (KeyboardInterrupt, EXIT_INTERRUPTED),
    (UsageError, EXIT_USAGE),
    (PZError, EXIT_ERROR),
    (ImportError, EXIT_ERROR),  # a missing extra: the message names it
    (OSError, EXIT_ERROR),
    (RuntimeError, EXIT_ERROR),
    (ValueError, EXIT_ERROR),
    (KeyError, EXIT_ERROR),
)


def exit_code(exc: BaseException) -> int | None:
    """The ``pz`` commands' exit code for ``exc`` (docs/cli.md, "Exit codes"); None for
    an exception that is a bug (the command lets it through, with its traceback)."""
    for cls, code in _EXIT_CODES:
        if isinstance(exc, cls):
            return code
    return None
