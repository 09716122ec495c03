"""Writing files safely: atomically (a temporary name, then a rename) and only into
folders that can be written, checked before any work is done; names that go into
paths checked to be plain file names; files read defensively (one line naming the
file for bytes that are not UTF-8)."""

from __future__ import annotations

import errno
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from torquemin.errors import TorqueminError, UserInputError

#: Longest name (characters) a scenario or study may have: it becomes part of file names.
MAX_NAME_LENGTH = 100


class WriteError(TorqueminError, OSError):
    """A file could not be written (full disk, no permission): the message names the
    path; nothing half-written is left under the final name. The CLI exits 1."""


def check_file_name(name: object, field: str = "name",
                    error: type[UserInputError] = UserInputError) -> str:
    """``name`` if it is a plain file name (a non-empty string of at most
    :data:`MAX_NAME_LENGTH` characters, no path separator, no NUL or other control
    character, not ``.``/``..``, no leading dot); else a one-line
    ``error`` naming ``field``."""
    if not isinstance(name, str) or not name.strip():
        raise error(f"must be a non-empty string, got {name!r}", field=field)
    if len(name) > MAX_NAME_LENGTH:
        raise error(f"is {len(name)} characters long; at most {MAX_NAME_LENGTH} "
                             "(it becomes part of file names)", field=field)
    bad = [c for c in name if c in "/\\" or ord(c) < 32 or ord(c) == 127]
    if bad or name.startswith(".") or (os.altsep and os.altsep in name):
        raise error(f"{name!r} is not a plain file name: no path separator, "
                             "control character or leading dot", field=field)
    return name


def path_under(folder: str | os.PathLike, *parts: str, field: str = "name") -> Path:
    """``folder / parts...``, refused (one line naming ``field``) unless it resolves to
    a path inside ``folder`` (so no name can write outside its output folder)."""
    folder = Path(folder)
    path = folder.joinpath(*parts)
    base = os.path.realpath(folder)
    real = os.path.realpath(path)
    if os.path.commonpath([base, real]) != base or real == base:
        raise UserInputError(f"{path} would be written outside {folder}", field=field)
    return path


def read_text(path: str | os.PathLike, error: type[UserInputError] = UserInputError,
              field: str = "file") -> str:
    """The UTF-8 text of ``path``; a file that cannot be read, is not UTF-8 or holds a
    NUL byte raises ``error`` in one line naming the file and ``field``."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"cannot read {path}: {exc.strerror or exc}", field=field) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path} is not UTF-8 text (byte {exc.start})", field=field) from None
    if "\0" in text:
        raise error(f"{path} holds a NUL byte; not a text file", field=field)
    return text


def _write_error(path: Path, exc: OSError) -> WriteError:
    reason = {errno.ENOSPC: "no space left on the device",
              errno.EDQUOT: "disk quota exceeded"}.get(exc.errno, exc.strerror or str(exc))
    return WriteError(f"cannot write {path}: {reason}")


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
    try:
        tmp = Path(temporary_beside(path))
    except OSError as exc:
        raise _write_error(path, exc) from None
    try:
        yield tmp
        if durable:
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # full disk, no permission: one line naming the path
        tmp.unlink(missing_ok=True)
        if isinstance(exc, WriteError):
            raise
        raise _write_error(path, exc) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike, data: str | bytes, durable: bool = False) -> Path:
    """Write ``data`` to ``path`` under a temporary name, then rename it."""
    with atomic_output(path, durable=durable) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)


def check_writable(folder: str | os.PathLike, field_name: str = "--out",
                   create: bool = True) -> Path:
    """Create ``folder`` if needed and check a file can be written in it; a one-line
    :class:`UserInputError` naming ``field_name`` if not. With ``create=False`` nothing
    is created: a missing folder is checked by its nearest existing parent."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UserInputError(f"{folder} is a file, not a folder", field=field_name)
    if not create and not folder.exists():
        parent = folder.absolute().parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
            raise UserInputError(f"cannot create {folder}: {parent} is not a writable "
                                 "folder", field=field_name)
        return folder
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise UserInputError(f"cannot write to {folder}: {exc.strerror or exc}",
                             field=field_name) from None
    return folder
