"""The run folder's lock: one run at a time in a folder."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import RunRefused


class Lock:
    """The run folder's lock: an exclusive ``flock`` on its lock file.

    The operating system releases it when the holder's process ends, however it ends
    (``kill -9``, a container's PID 1 going away), so no stale lock is left behind and
    no process's liveness has to be guessed; two runs that start at the same instant
    cannot both take it. The file stays (it holds the last holder's PID, for people);
    removing it could let two runs lock two different files of one name.
    """

    def __init__(self, path: Path):
        self.path = path
        self._fd: int | None = None

    def __enter__(self) -> Lock:
        import fcntl

        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RunRefused(f"{self.path.parent}: another run is in progress (lock {self.path})") from None
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the only descriptor releases the lock
            self._fd = None
