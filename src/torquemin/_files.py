"""Writing files safely: atomically (a temporary name, then a rename) and only into
folders that can be written, checked before any work is done."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from torquemin.errors import UserInputError


def current_umask() -> int:
    """The process's file-creation mask (temporary files of ``mkstemp`` are 0600; the
    final files get the permissions a plain ``open`` would give)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def temporary_beside(path: Path) -> str:
    """A new empty temporary file next to ``path`` (hidden name, same suffix), with
    the permissions of a plain ``open``; the caller renames or deletes it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~current_umask())
    return tmp


@contextmanager
def atomic_output(path: str | os.PathLike, durable: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path`` (after
    an fsync when ``durable``), on any error or interrupt delete it. So ``path`` is
    either complete or untouched."""
    path = Path(path)
    tmp = Path(temporary_beside(path))
    try:
        yield tmp
        if durable:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike, data: str | bytes, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` under a temporary name, then rename it."""
    with atomic_output(path, durable=durable) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)


def check_writable(folder: str | os.PathLike, field_name: str = "--out") -> Path:
    """Create ``folder`` if needed and check a file can be written in it; a one-line
    :class:`UserInputError` naming ``field_name`` if not."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise UserInputError(f"cannot write to {folder}: {exc.strerror or exc}",
                             field=field_name) from None
    return folder
