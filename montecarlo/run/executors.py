"""Where a run's chunks are solved: in this process across threads, in a process pool, or on
a Dask cluster (:mod:`montecarlo.run.cluster`); one fast solver per worker process.
"""

from __future__ import annotations

import functools
import os
import sys
from collections import deque
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

from ..mc.chunks import Chunk, fast_solver, loaded_solver, run_chunk
from ..mc.study import Study
from .checkpoints import inputs_digest

# One fast solver per worker process, built on first use (and one loaded solver).
_WORKER_SOLVER: dict = {}
_WORKER_LOADED: dict = {}


def _tune_malloc() -> None:
    """Undo a worker's ``MALLOC_TRIM_THRESHOLD_`` (Dask sets it for its workers).

    Setting it turns off glibc's adaptive mmap threshold, so every large temporary array
    becomes a fresh mmap with its page faults: a chunk ran 1.4-1.7 times slower so. Fixed
    thresholds that keep such arrays on the heap restore the speed.
    """
    if "MALLOC_TRIM_THRESHOLD_" not in os.environ or not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 32 * 2**20)  # M_MMAP_THRESHOLD: arrays below 32 MiB from the heap
        libc.mallopt(-1, 256 * 2**20)  # M_TRIM_THRESHOLD: keep up to 256 MiB of freed heap
    except (OSError, AttributeError):
        pass


def solver_of(study: Study):
    """This process's fast solver for the study, built once (in a worker, or here)."""
    key = (study.drive, study.profile_limit, study.clearance_limit, study.place_limit, study.bore_place_limit)
    if key not in _WORKER_SOLVER:
        _tune_malloc()
        _WORKER_SOLVER.clear()
        _WORKER_SOLVER[key] = fast_solver(study)
    return _WORKER_SOLVER[key]


def loaded_solver_of(study: Study):
    """This process's loaded fast solver for the study (None for a rigid study), built once."""
    if study.load is None:
        return None
    key = (study.drive, study.load, study.profile_limit, study.place_limit)
    if key not in _WORKER_LOADED:
        _WORKER_LOADED.clear()
        _WORKER_LOADED[key] = loaded_solver(study)
    return _WORKER_LOADED[key]


def _solve_chunk(study: Study, chunk: Chunk, parallel: bool = False, exact: bool = False):
    """One chunk with this process's fast solver: across its threads (``parallel``, for the
    serial path), or in one thread in a worker process (pool or Dask), where the workers
    are the parallelism. ``exact``: every sample through the exact solver instead."""
    if not parallel:  # a worker process: one thread for every kernel
        import numba

        numba.set_num_threads(1)
    if exact:
        return run_chunk(study, None, chunk)
    solver, loaded = solver_of(study), loaded_solver_of(study)
    solver.parallel = parallel
    if loaded is not None:
        loaded.parallel = parallel
    return run_chunk(study, solver, chunk, loaded)


@contextmanager
def executor(study: Study, workers: int, scheduler: str | None, say: Callable[[str], None], solver: str = "fast"):
    """Yields ``compute(chunks, on_result)``: the chunks solved here, in a pool or on Dask.

    A remote scheduler is reached before anything is written, so an unreachable one
    leaves the run folder as it was; a local pool or cluster starts only when there is
    work for it.
    """
    task = functools.partial(_solve_chunk, exact=solver == "exact")
    if scheduler is not None:
        from .cluster import client, run_chunks

        with client(scheduler, say=say) as c:
            yield lambda chunks, on_result: run_chunks(c, task, study, chunks, on_result, inputs_digest(study, solver))
        return

    def compute(chunks: list[Chunk], on_result) -> None:
        if workers > 1 and len(chunks) > 1:
            from . import cluster

            if cluster.available():
                from .cluster import client, run_chunks

                with client(None, workers, say=say) as c:
                    run_chunks(c, task, study, chunks, on_result, inputs_digest(study, solver))
                return
            # At most two chunks per worker in flight, taken in plan order: memory stays
            # bounded by the chunk size however many samples the study has.
            with ProcessPoolExecutor(max_workers=workers) as pool:
                pending: deque = deque()
                for chunk in chunks:
                    pending.append((chunk, pool.submit(task, study, chunk)))
                    if len(pending) >= 2 * workers:
                        done, future = pending.popleft()
                        on_result(done, future.result())
                while pending:
                    done, future = pending.popleft()
                    on_result(done, future.result())
            return
        for chunk in chunks:
            on_result(chunk, task(study, chunk, parallel=True))

    yield compute
