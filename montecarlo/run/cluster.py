"""Chunks as Dask tasks: an existing cluster (``--scheduler ADDRESS``) or a local one.

Dask is optional (``pip install 'montecarlo[distributed]'``). Each chunk is one task
whose result depends only on the study, the seed and the chunk's blocks
(:mod:`montecarlo.mc.chunks`), so a task Dask recomputes after losing a worker gives the same
numbers, and the runner writes each chunk's checkpoint once, under the chunk's own name:
nothing is lost or counted twice.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager

from .. import __version__
from ..errors import InputError
from ..mc.chunks import Chunk

CONNECT_TIMEOUT = "10s"  # to reach a scheduler before giving up
INSTALL_HINT = "pip install 'montecarlo[distributed]'"


class ClusterError(InputError):
    """Dask is missing, the scheduler cannot be reached, or its workers run another version."""


def available() -> bool:
    """Whether dask.distributed is installed."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")  # Dask's network protocols (not inproc://: that is this process)


def check_address(address: str) -> None:
    """Refuse, in one line, a ``--scheduler`` that is no network address of a scheduler."""
    from urllib.parse import urlsplit

    text = address if "://" in address else f"tcp://{address}"
    try:
        parts = urlsplit(text)
        port = parts.port
    except ValueError:
        parts, port = None, None
    if parts is None or parts.scheme not in SCHEMES or not parts.hostname or port is None or " " in address:
        raise ClusterError(
            f"--scheduler {address}: not a scheduler's address; give PROTOCOL://HOST:PORT with a protocol of "
            f"{', '.join(SCHEMES)} (for example tcp://scheduler-host:8786)"
        )


def require_dask() -> None:
    """Raise a one-line :class:`ClusterError` when dask.distributed is not installed."""
    if not available():
        raise ClusterError(f"--scheduler needs Dask's distributed scheduler, which is not installed: {INSTALL_HINT}")


def _worker_version() -> str:
    import montecarlo

    return montecarlo.__version__


@contextmanager
def client(scheduler: str | None = None, workers: int = 2, say: Callable[[str], None] | None = None) -> Iterator:
    """A Dask client: of the cluster at ``scheduler``, or of a local cluster of ``workers`` processes."""
    require_dask()
    from distributed import Client, LocalCluster

    say = say or (lambda message: None)
    if scheduler is None:
        import dask

        # Dask's default MALLOC_TRIM_THRESHOLD_ slows the solver down (see runner._tune_malloc).
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
            cluster = LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=logging.ERROR,
            )  # fmt: skip
        try:
            with Client(cluster) as c:
                say(f"local Dask cluster of {workers} worker processes; dashboard {c.dashboard_link}")
                yield c
        finally:
            cluster.close()
        return
    try:
        c = Client(scheduler, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as error:
        raise ClusterError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({error})") from None
    try:
        versions = set(c.run(_worker_version).values())
        if versions - {__version__}:
            raise ClusterError(
                f"--scheduler {scheduler}: workers run montecarlo {', '.join(sorted(versions))}, "
                f"this is {__version__}; install the same version on every worker"
            )
        say(f"Dask cluster {scheduler}: {len(c.scheduler_info()['workers'])} workers; dashboard {c.dashboard_link}")
        yield c
    finally:
        c.close()


def run_chunks(
    c, task: Callable, study, chunks: Sequence[Chunk], on_result: Callable[[Chunk, tuple], None], digest: str
) -> None:
    """Submit one task per chunk and hand each result to ``on_result`` as it completes.

    Task keys name the study's inputs (``digest``, the run's identity) and the chunk, so a
    resubmitted run shares the tasks of one still on the cluster instead of computing them
    twice.
    """
    from distributed import as_completed

    futures = {}
    for chunk in chunks:
        future = c.submit(task, study, chunk, key=f"montecarlo-{study.name}-{digest[:12]}-{chunk.key}")
        futures[future] = chunk
    for future in as_completed(futures):
        on_result(futures[future], future.result())
        future.release()
