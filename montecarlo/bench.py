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


def bench_monte_carlo(samples: int = 20_000, exact_samples: int = 20, run_samples: int = 10_000) -> dict[str, float]:
    """Samples per second of the fast path on the seed's Table 1 drive, and of a run.

    z1 = 43, IT7 profile and IT7 bores, a different error on every tooth and every bore,
    all metrics. Measured: the fast solver on ``samples`` samples (best of three) across
    this process's threads and in one thread; the exact solver on the first
    ``exact_samples`` of them, for the speed-up and the agreement; and one engine chunk of
    ``run_samples`` samples, which adds the sampling, the run-time exact check the issue
    asks for (0.5 % of the samples) and the result table.
    """
    import numba
    import numpy as np

    from .engine import Chunk, fast_solver, run_chunk
    from .kinematics import solve
    from .sampling import BLOCK, block_generator, draw_block

    study = bench_study(max(samples, run_samples))
    drive = study.drive
    start = time.perf_counter()
    solver = fast_solver(study)
    build = time.perf_counter() - start
    profile_zone, bore_zone = study.zones(7, 7)
    blocks = [
        draw_block(
            block_generator(1, 7, 7, b),
            BLOCK,
            43,
            8,
            profile_zone,
            bore_zone,
            study.profile_distribution,
            study.bore_distribution,
        )
        for b in range(-(-samples // BLOCK))
    ]
    profile = np.concatenate([b.profile for b in blocks])[:samples]
    clearance = np.concatenate([b.bore for b in blocks])[:samples]
    start = time.perf_counter()
    solver.solve(profile[:2], clearance[:2])  # compiles the kernels, or loads them from numba's cache
    warm_up = time.perf_counter() - start

    def best_rate(parallel: bool, count: int) -> tuple[float, dict]:
        solver.parallel = parallel
        times, result = [], {}
        for _ in range(3):
            start = time.perf_counter()
            result = solver.solve(profile[:count], clearance[:count])
            times.append(time.perf_counter() - start)
        return count / min(times), result

    fast_rate, fast = best_rate(True, samples)
    thread_rate, _ = best_rate(False, min(samples, 5000))
    start = time.perf_counter()
    exact = solve(drive, profile[:exact_samples], clearance[:exact_samples])
    exact_rate = exact_samples / (time.perf_counter() - start)
    agreement = {}
    for name in ("fluctuation_percent", "lost_motion_arcmin", "dphi_rad"):
        f, e = fast[name][:exact_samples], getattr(exact, name)
        agreement[name] = float(np.max(np.abs(f - e) / np.abs(e)))
    solver.parallel = True
    start = time.perf_counter()
    frame, check = run_chunk(study, solver, Chunk(7, 7, 0, -(-run_samples // BLOCK), run_samples))
    run_rate = len(frame) / (time.perf_counter() - start)
    return {
        "samples": samples, "threads": numba.get_num_threads(), "table_build_s": build, "warm_up_s": warm_up,
        "fast_samples_per_s": fast_rate, "thread_samples_per_s": thread_rate,
        "fallback_share": float(np.mean(fast["exact"])),
        "exact_samples": exact_samples, "exact_samples_per_s": exact_rate, "speed_up": fast_rate / exact_rate,
        "worst_fluctuation_difference": agreement["fluctuation_percent"],
        "worst_lost_motion_difference": agreement["lost_motion_arcmin"],
        "run_samples": len(frame), "run_checked": check["samples"], "run_samples_per_s": run_rate,
    }  # fmt: skip


def bench_study(samples: int):
    """The benchmark study: Table 1 drive, IT7/IT7, uniform and fully per-tooth errors."""
    from .reproduce import table1_drive
    from .sampling import Distribution
    from .study import Limits, Study

    return Study(
        path=Path("<bench>"), text="", name="bench", title="bench", seed=1, samples=samples, drive=table1_drive(43),
        profile_modification=0.0, profile_grades=(7,), bore_grades=(7,), profile_distribution=Distribution(),
        bore_distribution=Distribution(), tooth_to_tooth=1.0, limits=Limits(5.0, 3.0, 0.9, 0.95),
        profile_cost={7: 2.0}, bore_cost={7: 2.0},
    )  # fmt: skip


def peak_kib() -> int:
    """This process's peak resident memory [KiB]: ``VmHWM`` (``ru_maxrss`` would also
    count the parent's memory at ``fork``, which Linux carries over into the child)."""
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


_SOLVE_ONE_CHUNK = """
from montecarlo.bench import bench_study, peak_kib
from montecarlo.engine import Chunk, fast_solver, run_chunk
study = bench_study(2500)
run_chunk(study, fast_solver(study), Chunk(7, 7, 0, 5, 2500))
print(peak_kib())
"""

_ASSEMBLE = """
import sys
from pathlib import Path
from montecarlo.analysis import analyse_run
from montecarlo.bench import bench_study, peak_kib
from montecarlo.engine import plan, recommend, summarise
from montecarlo.runner import _gather
study = bench_study(int(sys.argv[1]))
folder = Path(sys.argv[2])
chunks = plan(study, 2500)
samples = _gather(folder / "chunks", chunks, folder / "samples.parquet")
cells = summarise(study, samples)
print(peak_kib())
chosen, _ = recommend(study, cells)
analyse_run(study, cells, samples, chosen)
print(peak_kib())
"""


def bench_memory(samples: int = 1_000_000) -> dict[str, float]:
    """Peak resident memory of a run's two parts, each in a fresh interpreter [MiB].

    * one chunk (2,500 samples) through the fast solver and the run-time check: what
      each worker holds, whatever the study's size;
    * the end of a run of ``samples`` samples of the Table 1 drive: every checkpoint
      streamed into ``samples.parquet``, the summary and the analysis. The checkpoints
      hold real sampled errors (the bulk of the bytes) and stand-in metrics, so this
      part needs no hours of solving.
    """
    import numpy as np
    import pandas as pd

    from .engine import METRICS, plan
    from .runner import write_parquet
    from .sampling import BLOCK, block_generator, draw_block

    chunk_kib = int(subprocess.run([sys.executable, "-c", _SOLVE_ONE_CHUNK], check=True, capture_output=True,
                                   text=True).stdout.split()[-1])  # fmt: skip
    study = bench_study(samples)
    zone_p, zone_b = study.zones(7, 7)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        for chunk in plan(study, 2500):
            parts = [
                draw_block(
                    block_generator(1, 7, 7, b),
                    BLOCK,
                    43,
                    8,
                    zone_p,
                    zone_b,
                    study.profile_distribution,
                    study.bore_distribution,
                )
                for b in range(chunk.first, chunk.first + chunk.blocks)
            ]
            profile = np.concatenate([p.profile for p in parts])[: chunk.samples]
            bore = np.concatenate([p.bore for p in parts])[: chunk.samples]
            rng = np.random.default_rng(chunk.first)
            frame = pd.DataFrame(
                {"sample": chunk.first * BLOCK + np.arange(chunk.samples), "profile_grade": 7, "bore_grade": 7,
                 "profile_error_mm": list(profile), "bore_error_mm": list(bore),
                 **{name: rng.gamma(4.0, 0.5, chunk.samples) for name in METRICS},
                 "exact": False}
            )  # fmt: skip
            frame["passed"] = frame["fluctuation_percent"] < 5.0
            write_parquet(Path(folder) / "chunks" / f"{chunk.key}.parquet", frame)
        written = time.perf_counter() - start
        start = time.perf_counter()
        out = subprocess.run([sys.executable, "-c", _ASSEMBLE, str(samples), folder], check=True, capture_output=True,
                             text=True)  # fmt: skip
        assemble = time.perf_counter() - start
        size = (Path(folder) / "samples.parquet").stat().st_size
    return {
        "samples": samples,
        "chunk_peak_mib": chunk_kib / 1024,
        "summary_peak_mib": int(out.stdout.split()[-2]) / 1024,
        "assemble_peak_mib": int(out.stdout.split()[-1]) / 1024,
        "assemble_s": assemble,
        "checkpoints_written_s": written,
        "samples_parquet_mib": size / 2**20,
    }
