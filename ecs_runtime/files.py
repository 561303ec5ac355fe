"""Reading the files a user names and writing the files a run leaves, so that neither can hang, crash or escape.

- read_text: only a regular file under a size limit (a directory, a FIFO, /dev/zero or a symlink loop is one clear
  error, never a hang or a MemoryError), UTF-8.
- write_text_atomic: a temporary file in the same folder, then rename: a reader (or a crash) sees the old file or
  the new one, never half of one.
- slug: a name from a goal or model file made safe to be part of a file name (no separators, no `..`).
"""
from __future__ import annotations

import errno
import os
import re
import stat
import tempfile
from pathlib import Path

# Goals, configs, calibrations and model metadata are small; a larger file is not one of them.
MAX_INPUT_BYTES = 16 * 1024 * 1024


class InputFileError(ValueError):
    """The file cannot be used as input; the message names it and says why."""

    def __init__(self, message: str, not_found: bool = False):
        super().__init__(message)
        self.not_found = not_found


def read_text(path, what: str = "file", max_bytes: int = MAX_INPUT_BYTES) -> str:
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO with no writer would otherwise wait forever.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputFileError(f"{what} {path}: file not found", not_found=True) from None
    except IsADirectoryError:
        raise InputFileError(f"{what} {path}: is a directory, not a file") from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise InputFileError(f"{what} {path}: symbolic link loop") from None
        raise InputFileError(f"{what} {path}: cannot open: {exc.strerror}") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        if stat.S_ISDIR(info.st_mode):
            raise InputFileError(f"{what} {path}: is a directory, not a file")
        raise InputFileError(f"{what} {path}: not a regular file (a device, FIFO or socket)")
    if info.st_size > max_bytes:
        os.close(fd)
        raise InputFileError(f"{what} {path}: {info.st_size} bytes, more than the {max_bytes} a {what} may have")
    with os.fdopen(fd, "rb") as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise InputFileError(f"{what} {path}: more than the {max_bytes} bytes a {what} may have")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputFileError(f"{what} {path}: not a UTF-8 text file") from None


def write_text_atomic(path, text: str) -> None:
    """Writes text to path through a temporary file and a rename; OSError (a full disk, say) leaves path as it was."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def slug(name: str, max_length: int = 64) -> str:
    """name as a safe file-name part: other characters become '-', no leading dots, never empty."""
    out = _UNSAFE.sub("-", name).strip("-").lstrip(".")
    out = out.replace("..", "-")[:max_length].strip("-")
    return out or "unnamed"
