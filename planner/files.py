"""File input and output: TOML files read as TOML reads them; atomic output.

:func:`load_toml` reads a scenario or sweep file the way ``tomllib.load``
does (UTF-8, no newline translation: a lone CR is not TOML), with one
message for whichever of reading, decoding or parsing fails.

Every file the package writes appears whole or not at all: a temporary file
in the target's folder is written, given the mode the umask gives new files
(``mkstemp`` makes it owner-only), then renamed over the target; on any
error, or an interrupt, the temporary file is removed and the target is left
as it was.
"""

from __future__ import annotations

import os
import tempfile
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from planner.exceptions import OutputError

__all__ = [
    "check_output_file",
    "check_output_folder",
    "load_toml",
    "write_atomic",
    "write_text_atomic",
]


def load_toml(path: Path) -> dict[str, Any]:
    """The TOML document in ``path``.

    Raises:
        ValueError: One line naming the file and the problem: it cannot be
            read, is not UTF-8 text (the byte and its offset), or is not
            valid TOML (tomllib's line and column).
    """
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read {path}: {exc.strerror or exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{path} is not UTF-8 text, as TOML files are: byte 0x{raw[exc.start]:02x} "
            f"at offset {exc.start}"
        ) from exc
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path} is not valid TOML: {exc}") from exc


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


def _writable_folder(folder: Path, asked: Path) -> None:
    """``folder`` (or, if missing, its nearest existing ancestor) takes new files."""
    probe = folder
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise OutputError(str(asked), f"'{probe}' is a file, not a folder")
    try:  # a real probe: permission bits say nothing for root, nor for read-only mounts
        fd, tmp = tempfile.mkstemp(prefix=".planner-probe.", dir=probe)
    except OSError as exc:
        raise OutputError(str(asked), f"cannot write in '{probe}': {exc.strerror}") from exc
    os.close(fd)
    os.unlink(tmp)


def check_output_folder(path: str | Path) -> Path:
    """Check, before any work, that ``path`` can be (or become) a folder that takes files.

    Raises:
        OutputError: ``path`` is an existing file, or it (or the folder it
            would be made in) cannot be written.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(str(path), "is an existing file; --out takes a folder")
    _writable_folder(path, path)
    return path


def check_output_file(path: str | Path) -> Path:
    """Check, before any work, that the file ``path`` can be created or replaced.

    Raises:
        OutputError: ``path`` is a folder, or its folder (or the folder it
            would be made in) cannot be written.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(str(path), "is a folder; give a file name")
    _writable_folder(path.parent, path)
    return path
