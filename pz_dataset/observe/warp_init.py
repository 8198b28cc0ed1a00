"""Warp, imported and initialized quietly: one place for every process that uses it.

Warp prints a start-up banner and a "Module ... load on device" line per
compiled module on stdout, and its native library warns on stderr when it finds
no CUDA driver, which on a CPU machine is expected. :func:`quiet_warp` sets
Warp's log level to errors before ``wp.init()`` and initializes it with the
native library's stderr captured: the missing-driver warning goes to this
module's log at debug level, any other line is written back to stderr. Call it
(not ``import warp``) wherever Warp is first used, generator worker processes
included; it is cheap after the first call.
"""

from __future__ import annotations

import logging
import os
import sys
import tempfile
from typing import Any

log = logging.getLogger(__name__)

__all__ = ["quiet_warp"]

_READY = False

#: what the native library says when there is no CUDA driver (expected on a CPU machine)
_NO_DRIVER = "Could not find or load the NVIDIA CUDA driver"


def quiet_warp() -> Any:
    """The ``warp`` module, its banner and per-module messages off, initialized."""
    import warp as wp

    cfg = wp.config
    if hasattr(wp, "LOG_ERROR"):  # Warp >= 1.18: one log level
        cfg.log_level = wp.LOG_ERROR
    else:  # older Warp: quiet (no banner, no module-load lines) and not verbose
        cfg.quiet = True
        cfg.verbose = False
    global _READY
    if not _READY:  # wp.init() is idempotent; this skips the fd juggling after the first
        _init_capturing_stderr(wp)
        _READY = True
    return wp


def _init_capturing_stderr(wp: Any) -> None:
    """``wp.init()`` with file descriptor 2 captured, then replayed without the
    missing-driver warning."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (captured by a test)
        wp.init()
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), fd)
        try:
            wp.init()
        finally:
            os.dup2(saved, fd)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read().decode("utf-8", "replace")
    for line in text.splitlines():
        if _NO_DRIVER in line:
            log.debug("%s", line.strip())
        elif line.strip():
            print(line, file=sys.stderr)
