"""Writing files safely: atomically, where the user meant, never over an input.

Every file the tool writes goes through a temporary file in its folder, renamed into
place, so a reader (or a run killed half-way) sees the old file or the new one, never a
part. An output given by the user is checked first (:func:`output_path`).
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path

from ..errors import InputError


def _file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


FILE_MODE = _file_mode()  # mkstemp makes files private; results are for sharing


class OutputError(InputError):
    """An output path that is a folder, a device, or one of the inputs."""


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write ``path`` through a temporary file in its folder, renamed into place.

    An error of the file system (no permission, a full disk, a path under a file) is
    raised as an :class:`OSError` naming ``path``.
    """
    path = Path(path)
    try:
        # A path under a file (or a dangling link): mkdir would say "File exists", which names the wrong trouble.
        above = next((p for p in path.parents if os.path.lexists(p)), None)
        if above is not None and not above.is_dir():
            raise OSError(errno.ENOTDIR, f"{above} is not a folder", str(path))
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as error:
        raise OSError(error.errno, error.strerror, str(path)) from None
    os.close(fd)
    try:
        write(Path(temporary))
        os.chmod(temporary, FILE_MODE)
        os.replace(temporary, path)
    except OSError as error:
        Path(temporary).unlink(missing_ok=True)
        raise OSError(error.errno, error.strerror, str(path)) from None
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    """Write a text file (UTF-8) atomically."""
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def output_path(path: str | os.PathLike[str], inputs: Iterable[str | os.PathLike[str]] = ()) -> Path:
    """Where to write the output ``path`` a user gave.

    A symbolic link is written through, to its target (the link stays a link); a folder,
    a device or any other file that is not a regular one is refused, and so is an output
    that is one of ``inputs``. Raises :class:`OutputError` naming the path.
    """
    given = Path(path)
    target = given.resolve() if given.is_symlink() else given
    if target.exists() and not target.is_file():
        kind = "a folder" if target.is_dir() else "not a regular file"
        raise OutputError(f"{given}: is {kind}; give the path of a file to write")
    for source in inputs:
        if target.resolve() == Path(source).resolve() or (target.exists() and os.path.samefile(target, source)):
            raise OutputError(f"{given}: is the input {source}; give another file to write")
    return target
