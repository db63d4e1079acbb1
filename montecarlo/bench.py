"""Benchmarks (``montecarlo bench``): measured wall times, never asserted by tests."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .cases import write_atomically
from .reproduce import paper_cases


def paper_cells_csv(path: Path) -> int:
    """Write the 145 paper cells as a ``montecarlo evaluate`` input; returns the row count."""
    rows = [row for _, row in paper_cases()]
    header = list(dict.fromkeys(column for row in rows for column in row))
    write_atomically(path, header, ({c: row.get(c, "") for c in header} for row in rows))
    return len(rows)


def bench_paper_cells(repeats: int = 3) -> dict[str, float]:
    """Wall time of ``montecarlo evaluate`` on all 145 paper cells in one call.

    Runs the command in a fresh interpreter (start-up included) ``repeats`` times and
    reports the best and the median, with the in-process solve time for comparison.
    """
    from .cases import evaluate, read_cases

    with tempfile.TemporaryDirectory() as folder:
        source = Path(folder) / "paper_cells.csv"
        target = Path(folder) / "out.csv"
        cells = paper_cells_csv(source)
        command = [sys.executable, "-m", "montecarlo", "evaluate", str(source), "-o", str(target)]
        walls = []
        for _ in range(repeats):
            start = time.perf_counter()
            subprocess.run(command, check=True, capture_output=True)
            walls.append(time.perf_counter() - start)
        _, cases = read_cases(source)
        start = time.perf_counter()
        evaluate(cases)
        solve_time = time.perf_counter() - start
    walls.sort()
    return {"cells": cells, "wall_best_s": walls[0], "wall_median_s": walls[len(walls) // 2], "solve_s": solve_time}
