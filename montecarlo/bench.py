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


def bench_monte_carlo(samples: int = 2000, exact_samples: int = 20) -> dict[str, float]:
    """Samples per second of the Monte Carlo engine on the seed's Table 1 drive.

    z1 = 43, IT7 profile and IT7 bores, a different error on every tooth and every bore,
    all metrics; one process. The exact solver runs on the first ``exact_samples`` of the
    same samples for the speed-up.
    """
    import math

    from .engine import Chunk, fast_solver, run_chunk
    from .kinematics import solve
    from .reproduce import table1_drive
    from .sampling import BLOCK, Distribution, block_generator, draw_block
    from .study import Limits, Study

    drive = table1_drive(43)
    study = Study(
        path=Path("<bench>"), text="", name="bench", title="bench", seed=1, samples=samples, drive=drive,
        profile_modification=0.0, profile_grades=(7,), bore_grades=(7,), profile_distribution=Distribution(),
        bore_distribution=Distribution(), tooth_to_tooth=1.0, limits=Limits(5.0, 3.0, 0.9, 0.95),
        profile_cost={7: 2.0}, bore_cost={7: 2.0},
    )  # fmt: skip
    start = time.perf_counter()
    solver = fast_solver(study)
    build = time.perf_counter() - start
    blocks = math.ceil(samples / BLOCK)
    start = time.perf_counter()
    for block in range(blocks):
        run_chunk(study, solver, Chunk(7, 7, block, 1, BLOCK))
    fast = time.perf_counter() - start
    profile_zone, bore_zone = study.zones(7, 7)
    uniform = Distribution()
    errors = draw_block(block_generator(1, 7, 7, 0), BLOCK, 43, 8, profile_zone, bore_zone, uniform, uniform)
    start = time.perf_counter()
    solve(drive, errors.profile[:exact_samples], errors.bore[:exact_samples])
    exact = time.perf_counter() - start
    fast_rate = blocks * BLOCK / fast
    exact_rate = exact_samples / exact
    return {"samples": blocks * BLOCK, "table_build_s": build, "fast_samples_per_s": fast_rate,
            "exact_samples_per_s": exact_rate, "speed_up": fast_rate / exact_rate}  # fmt: skip
