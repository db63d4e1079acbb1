"""Compiled kernels across this process's threads.

The kernels release the GIL (``nogil=True``), so plain Python threads run them in
parallel; numba's own parallel loops would compile every kernel a second time (about a
fifth of the first-use compilation). The number of threads is numba's
(``NUMBA_NUM_THREADS``, by default the cores; a worker process sets it to 1).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numba

SLICES_PER_THREAD = 8  # slices per thread: samples differ in cost, so threads finish together

_POOL: dict[int, ThreadPoolExecutor] = {}


def in_slices(kernel: Callable[[int, int], None], count: int, minimum: int = 1) -> None:
    """Call ``kernel(first, last)`` on slices covering ``0 .. count − 1``, across threads.

    ``minimum``: the fewest items a slice is worth (below it, fewer slices); a single
    slice runs in this thread.
    """
    threads = numba.get_num_threads()
    slices = max(1, min(threads * SLICES_PER_THREAD, count // max(1, minimum)))
    if threads == 1 or slices == 1:
        kernel(0, count)
        return
    pool = _POOL.get(threads)
    if pool is None:
        pool = _POOL[threads] = ThreadPoolExecutor(threads, thread_name_prefix="montecarlo")
    bounds = [(i * count // slices, (i + 1) * count // slices) for i in range(slices)]
    for future in [pool.submit(kernel, first, last) for first, last in bounds]:
        future.result()
