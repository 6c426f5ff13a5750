"""Atomic file output: every file the package writes appears whole or not at all.

A temporary file in the target's folder is written, given the mode the umask
gives new files (``mkstemp`` makes it owner-only), then renamed over the
target; on any error, or an interrupt, the temporary file is removed and the
target is left as it was.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

__all__ = ["write_atomic", "write_text_atomic"]


def write_atomic(
    path: str | Path, write: Callable[[IO[Any]], object], binary: bool = False
) -> Path:
    """Write ``path`` atomically through ``write(file)``; missing parent folders are made.

    Args:
        path: The target file.
        write: Writes the content into the open temporary file.
        binary: Open the temporary file in binary mode (else UTF-8 text).

    Returns:
        The path written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        mode, encoding = ("wb", None) if binary else ("w", "utf-8")
        with open(fd, mode, encoding=encoding) as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`write_atomic`)."""
    return write_atomic(path, lambda f: f.write(text))
