"""Benchmarks (``montecarlo bench``): measured wall times, never asserted by tests."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .io.cases import write_atomically
from .paper.reproduce import paper_cases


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
    from .io.cases import evaluate, read_cases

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


def bench_monte_carlo(samples: int = 20_000, exact_samples: int = 64, run_samples: int = 10_000) -> dict[str, float]:
    """Samples per second of the fast path and of the exact solver on the seed's Table 1 drive.

    z1 = 43, IT7 profile and IT7 bores, a different error on every tooth and every bore,
    all metrics. Measured: the fast solver on ``samples`` samples (best of three) across
    this process's threads and in one thread; the exact solver on the first
    ``exact_samples`` of them across this process's threads (the run-time audit's rate),
    for the speed-up and the agreement; and one engine chunk of ``run_samples`` samples,
    which adds the sampling and the result table.
    """
    import numba
    import numpy as np

    from .mc.audit import relative_difference
    from .mc.chunks import Chunk, fast_solver, run_chunk
    from .mc.sampling import BLOCK
    from .model.kinematics import solve

    study = bench_study(max(samples, run_samples))
    drive = study.drive
    start = time.perf_counter()
    solver = fast_solver(study)
    build = time.perf_counter() - start
    profile, bore_error = _table1_samples(study, samples)
    start = time.perf_counter()
    solver.solve(profile[:2], bore_error[:2])  # compiles the kernels, or loads them from numba's cache
    warm_up = time.perf_counter() - start
    fast_rate, fast = _best_rate(solver, profile, bore_error, True, samples)
    thread_rate, _ = _best_rate(solver, profile, bore_error, False, min(samples, 5000))
    solve(drive, profile[:2], bore_error[:2])  # the exact solver's kernels, compiled or loaded
    start = time.perf_counter()
    exact = solve(drive, profile[:exact_samples], bore_error[:exact_samples])
    exact_rate = exact_samples / (time.perf_counter() - start)
    agreement = {}
    for name in ("fluctuation_percent", "lost_motion_arcmin", "dphi_rad"):
        agreement[name] = float(np.nanmax(relative_difference(fast[name][:exact_samples], getattr(exact, name))))
    solver.parallel = True
    start = time.perf_counter()
    frame, _ = run_chunk(study, solver, Chunk(7, 7, 0, -(-run_samples // BLOCK), run_samples))
    run_rate = len(frame) / (time.perf_counter() - start)
    return {
        "samples": samples, "threads": numba.get_num_threads(), "table_build_s": build, "warm_up_s": warm_up,
        "fast_samples_per_s": fast_rate, "thread_samples_per_s": thread_rate,
        "fallback_share": float(np.mean(fast["exact"])),
        "exact_samples": exact_samples, "exact_samples_per_s": exact_rate, "speed_up": fast_rate / exact_rate,
        "worst_fluctuation_difference": agreement["fluctuation_percent"],
        "worst_lost_motion_difference": agreement["lost_motion_arcmin"],
        "run_samples": len(frame), "run_samples_per_s": run_rate,
    }  # fmt: skip


def bench_tip_events(samples: int = 2000, seed: int = 5) -> list[dict]:
    """How often the fast path and the exact solver disagree on tip events.

    The Table 1 drive at IT6/IT7 and IT7/IT7 with a different error on every tooth and
    bore: ``samples`` samples each through the fast path, and the tip events among them
    (rigid fluctuation of 50 % or more, :data:`montecarlo.mc.audit.TIP_EVENT`) through the
    exact solver, compared as the run-time audit compares them (:func:`montecarlo.mc.audit.compare`).
    """
    import numpy as np
    import pandas as pd

    from .mc import audit
    from .mc.chunks import fast_solver
    from .mc.sampling import BLOCK, block_generator, draw_block

    study = bench_study(samples)
    solver = fast_solver(study.replace(profile_grades=(6, 7), bore_grades=(6, 7)))
    rows = []
    for grades in ((6, 7), (7, 7)):
        pz, bz = study.zones(*grades)
        blocks = [
            draw_block(block_generator(seed, *grades, b), BLOCK, 43, 8, pz, bz, study.profile_distribution,
                       study.bore_distribution)
            for b in range(-(-samples // BLOCK))
        ]  # fmt: skip
        profile = np.concatenate([b.profile for b in blocks])[:samples]
        bore = np.concatenate([b.bore for b in blocks])[:samples]
        fast = solver.solve(profile, bore)
        tip = np.flatnonzero(fast["fluctuation_percent"] >= audit.TIP_EVENT)
        exact = audit.solve_exactly(study, profile[tip], bore[tip])
        frame = pd.DataFrame({"profile_grade": grades[0], "bore_grade": grades[1], "sample": tip, "reason": "tip"})
        for name in audit.COMPARED:
            frame[name], frame[f"exact_{name}"] = fast[name][tip], exact[name]
        compared = audit.compare(frame)
        rows.append({
            "grades": grades, "samples": samples, "tip_events": int(tip.size),
            "disagreements": int(compared["disagrees"].sum()),
            "exact_tip_events": int((exact["fluctuation_percent"] >= audit.TIP_EVENT).sum()),
            **{f"largest_{m}": float(np.nanmax(compared[f"difference_{m}"], initial=0.0)) for m in audit.COMPARED},
        })  # fmt: skip
    return rows


def bench_study(samples: int):
    """The benchmark study: Table 1 drive, IT7/IT7, uniform and fully per-tooth errors."""
    from .mc.sampling import Distribution
    from .mc.study import Limits, Study
    from .paper.reproduce import table1_drive

    return Study(
        path=Path("<bench>"), text="", name="bench", title="bench", seed=1, samples=samples, drive=table1_drive(43),
        profile_modification=0.0, profile_grades=(7,), bore_grades=(7,), profile_distribution=Distribution(),
        bore_distribution=Distribution(), tooth_to_tooth=1.0, limits=Limits(5.0, 3.0, 0.9, 0.95),
        profile_cost={7: 2.0}, bore_cost={7: 2.0},
    )  # fmt: skip


# Whole runs of ``montecarlo run`` as a user starts them: a fresh interpreter per run,
# start-up, the pool, the run-time audit, the analysis and the report included.

_RUN_STUDY_NAME = "bench_run"
_RUN_COMBINATIONS = 4  # profile_grades × bore_grades below
_RUN_STUDY = """\
# Benchmark study: the seed paper's Table 1 drive (as studies/csoban2022.toml) at
# IT6/IT7 profile and bores, a different error on every tooth and every bore.
[study]
name = "bench_run"
title = "Benchmark: Table 1 drive (z1 = 43), profile and bore grades IT6–IT7"
seed = 21
samples = 500

[drive]
z1 = 43
module_mm = 3.0
addendum_factor = 0.25
pin_factor = 1.0
output_pins = 8
output_pin_diameter_mm = 20.0
bolt_circle_diameter_mm = 80.0
bore_diameter_mm = 22.25

[tolerances]
profile_grades = [6, 7]
bore_grades = [6, 7]

[limits]
fluctuation_percent = 5.0
lost_motion_arcmin = 3.0
target_yield = 0.9
"""

_WARM_UP_SAMPLES = 20  # per combination
_PROVENANCE_TIMINGS = ("status", "started", "finished", "wall_time_s", "chunks", "chunks_resumed", "workers")


def _quiet(message: str) -> None:
    """A ``say`` that says nothing."""


def _tail(text: str, lines: int = 5) -> str:
    """The last ``lines`` non-empty lines of ``text``."""
    return "\n".join([line for line in text.splitlines() if line.strip()][-lines:])


def write_run_study(folder: Path) -> Path:
    """Write the benchmark study (``bench_run``: Table 1 drive, IT6–IT7 × IT6–IT7) into ``folder``.

    Returns
    -------
    Path
        The study file.
    """
    path = Path(folder) / f"{_RUN_STUDY_NAME}.toml"
    path.write_text(_RUN_STUDY, encoding="utf-8")
    return path


def _run_command(study: Path, samples: int, workers: int, out: Path, quiet: bool = True) -> list[str]:
    command = [sys.executable, "-m", "montecarlo", "run", str(study), "--samples", str(samples)]
    command += ["--workers", str(workers), "--out", str(out)]
    return command + (["--quiet"] if quiet else [])


def _run_provenance(out: Path) -> dict | None:
    """The timings of ``out/bench_run/provenance.json``, or None where there is none."""
    try:
        provenance = json.loads((out / _RUN_STUDY_NAME / "provenance.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    timings = {key: provenance[key] for key in _PROVENANCE_TIMINGS if key in provenance}
    for key in ("stage_s", "audit"):
        if key in provenance:
            timings[key] = provenance[key]
    return timings


def _folder_mib(folder: Path) -> float:
    """Size of the files under ``folder`` [MiB] (0 where it does not exist)."""
    total = 0
    for path in Path(folder).rglob("*"):
        try:
            if path.is_file():
                total += path.stat().st_size
        except OSError:
            pass
    return total / 2**20


def bench_run_throughput(small: int = 2000, large: int = 20_000, workers: int = 2, say=print) -> dict:
    """Marginal throughput of a whole ``montecarlo run`` [samples/s].

    Writes the benchmark study (the Table 1 drive, profile and bore grades IT6–IT7, four
    combinations, a different error on every tooth and bore, seed 21) into a temporary
    folder and runs ``python -m montecarlo run STUDY --samples N --workers W --quiet`` in a
    fresh interpreter for ``N = small`` and ``N = large``. The difference of the two wall
    times removes what a run costs whatever its size (start-up, the pool, kernels, the
    analysis, the worst-case search and the report), so
    ``marginal_samples_per_s = 4·(large − small) / (wall_large − wall_small)`` is what one
    more sample costs, its share of the run-time audit included. A run of 20 samples per
    combination goes first (``warm_up``): the first of a series of runs is slower by
    several seconds (numba's kernels compiled again after a change to their module, or
    loaded, files read afresh), which would otherwise shrink the difference.

    Parameters
    ----------
    small, large
        Samples per grade combination of the two runs (``large > small``).
    workers
        ``--workers`` of both runs.
    say
        Progress callback (one line before and after each run), or None.

    Returns
    -------
    dict
        ``combinations``, ``workers``; per run (``warm_up``, ``small`` and ``large``):
        ``samples`` (all combinations), ``wall_s``, ``samples_per_s``, ``exit_code``,
        ``answer`` (the last line of stdout), ``stderr_tail`` (where the run failed) and
        ``provenance`` (its timings and audit, or None); ``marginal_samples_per_s``
        and the same from the runs' own ``wall_time_s`` (``marginal_run_samples_per_s``,
        start-up and report left out), None unless both runs completed and the large one
        took longer.
    """
    say = say or _quiet
    result: dict = {"combinations": _RUN_COMBINATIONS, "workers": workers}
    with tempfile.TemporaryDirectory(prefix="montecarlo-bench-") as folder:
        study = write_run_study(Path(folder))
        for label, per_combination in (("warm_up", _WARM_UP_SAMPLES), ("small", small), ("large", large)):
            out = Path(folder) / f"out_{label}"
            samples = _RUN_COMBINATIONS * per_combination
            say(f"run throughput: {label} run, {samples:,} samples, {workers} workers ...")
            start = time.perf_counter()
            done = subprocess.run(
                _run_command(study, per_combination, workers, out), capture_output=True, text=True, cwd=folder
            )
            wall = time.perf_counter() - start
            run = {
                "samples_per_combination": per_combination,
                "samples": samples,
                "wall_s": wall,
                "samples_per_s": samples / wall,
                "exit_code": done.returncode,
                "answer": _tail(done.stdout, 1),
                "stderr_tail": _tail(done.stderr) if done.returncode else "",
                "provenance": _run_provenance(out),
            }
            result[label] = run
            say(f"run throughput: {label} run, exit {done.returncode}, {wall:.1f} s")
    small_run, large_run = result["small"], result["large"]
    ok = small_run["exit_code"] == 0 and large_run["exit_code"] == 0
    extra = _RUN_COMBINATIONS * (large - small)
    gap = large_run["wall_s"] - small_run["wall_s"]
    result["marginal_samples_per_s"] = extra / gap if ok and gap > 0 else None
    inner = [(r["provenance"] or {}).get("wall_time_s") for r in (small_run, large_run)]
    ok_inner = ok and None not in inner and inner[1] > inner[0]
    result["marginal_run_samples_per_s"] = extra / (inner[1] - inner[0]) if ok_inner else None
    return result


def _failure(run: dict) -> str:
    tail = run.get("stderr_tail", "").splitlines()
    return f"exit {run['exit_code']}" + (f" ({tail[-1]})" if tail else "")


def format_run_throughput(result: dict) -> str:
    """One line (two where a run failed) for :func:`bench_run_throughput`."""
    small, large = result["small"], result["large"]
    marginal = result["marginal_samples_per_s"]
    inner = result["marginal_run_samples_per_s"]
    head = (
        f"whole run, {result['combinations']} combinations, {result['workers']} workers: "
        f"{small['samples']:,} samples in {small['wall_s']:.1f} s ({small['samples_per_s']:,.0f}/s), "
        f"{large['samples']:,} in {large['wall_s']:.1f} s ({large['samples_per_s']:,.0f}/s); "
    )
    if marginal is None:
        failed = [f"{label} run {_failure(r)}" for label, r in (("small", small), ("large", large)) if r["exit_code"]]
        why = "; ".join(failed) or "the large run was not slower than the small one: larger sizes needed"
        return head + "marginal not measured (target ≥ 10,000 samples/s)\n  " + why
    within = f", {inner:,.0f} within the runs" if inner is not None else ""
    verdict = "met" if marginal >= 10_000 else "not met"
    return head + f"marginal {marginal:,.0f} samples/s{within} (target ≥ 10,000: {verdict})"


def _children(pid: int) -> list[int] | None:
    """Child pids from ``/proc/PID/task/*/children``, or None where the kernel has no such file."""
    found, seen = [], False
    for path in Path(f"/proc/{pid}/task").glob("*/children"):
        try:
            found += [int(word) for word in path.read_text().split()]
            seen = True
        except (OSError, ValueError):
            pass
    return found if seen else None


def _parents() -> dict[int, list[int]]:
    """Every process's children, from the parent pid in ``/proc/*/stat``."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue  # gone meanwhile
        # The command name (field 2) is in parentheses and may itself hold spaces or ')'.
        parent = int(stat[stat.rindex(")") + 2 :].split()[1])
        children.setdefault(parent, []).append(int(entry.name))
    return children


def process_tree(root: int) -> list[int]:
    """``root`` and all its living descendants."""
    table = None
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        found = _children(pid) if table is None else None
        if found is None:
            table = table if table is not None else _parents()
            found = table.get(pid, [])
        todo += found
    return tree


def _proc_kib(path: str, field: str) -> int:
    """The ``field`` line of a ``/proc`` file [KiB]; 0 where the process is gone or it is unreadable."""
    try:
        with open(path, encoding="ascii", errors="replace") as lines:
            for line in lines:
                if line.startswith(field):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def rss_kib(pid: int) -> int:
    """Resident memory of one process [KiB] (``VmRSS``; 0 for a gone or zombie process)."""
    return _proc_kib(f"/proc/{pid}/status", "VmRSS:")


def pss_kib(pid: int) -> int:
    """Proportional resident memory of one process [KiB] (``Pss`` of ``smaps_rollup``: each
    shared page divided among the processes sharing it; 0 where unreadable)."""
    return _proc_kib(f"/proc/{pid}/smaps_rollup", "Pss:")


def _command_line(pid: int) -> str:
    """The first 80 characters of a process's command line ("?" where it is gone)."""
    try:
        words = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "?"
    return " ".join(w.decode(errors="replace") for w in words if w)[:80]


def bench_million(samples_per_combination: int = 250_000, workers: int = 2, say=print) -> dict:
    """Wall time and peak memory of a 10^6-sample ``montecarlo run``.

    The benchmark study of :func:`bench_run_throughput` (four combinations) with
    ``--samples samples_per_combination`` in a fresh interpreter. A thread reads every
    0.2 s the ``VmRSS`` of the run's process and of all its descendants (workers, the
    pool's helpers) and keeps the peak of the sum. The sum counts pages shared between
    processes (libraries, pages inherited at ``fork``) once per process, so it is an
    upper bound of the memory in use; the peak sum of ``Pss`` (each shared page divided
    among its processes) is measured beside it.

    Parameters
    ----------
    samples_per_combination
        ``--samples`` of the run (250,000: 10^6 samples in all).
    workers
        ``--workers`` of the run.
    say
        Progress callback: the run's own progress lines, at most one every 30 s, with the
        tree's memory at that moment; or None.

    Returns
    -------
    dict
        ``samples``, ``workers``, ``wall_s``, ``exit_code``, ``answer`` (last line of
        stdout), ``stderr_tail`` (where the run failed), ``peak_tree_rss_mib``,
        ``peak_rss_by_process`` (each process's RSS at that peak [MiB], its command line),
        ``peak_tree_pss_mib``, ``peak_processes`` (largest tree seen), ``polls``, ``run_folder_mib`` (the run's
        folder at the end), ``samples_parquet_mib`` and ``provenance`` (the run's timings
        and audit, or None).
    """
    import threading
    from collections import deque

    say = say or _quiet
    samples = _RUN_COMBINATIONS * samples_per_combination
    peak = {"kib": 0, "pss_kib": 0, "processes": 0, "polls": 0, "now_kib": 0, "by_process": []}
    stderr_lines: deque[str] = deque(maxlen=200)
    stdout_lines: deque[str] = deque(maxlen=20)
    with tempfile.TemporaryDirectory(prefix="montecarlo-bench-") as folder:
        study = write_run_study(Path(folder))
        out = Path(folder) / "out"
        say(f"10^6 run: {samples:,} samples, {workers} workers ...")
        stop = threading.Event()
        start = time.perf_counter()
        child = subprocess.Popen(
            _run_command(study, samples_per_combination, workers, out, quiet=False),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=folder,
        )

        def poll() -> None:
            while True:
                tree = process_tree(child.pid)
                each = [(pid, rss_kib(pid)) for pid in tree]
                total = sum(kib for _, kib in each)
                peak["now_kib"] = total
                if total > peak["kib"]:
                    peak["kib"] = total
                    peak["by_process"] = [
                        {"pid": pid, "rss_mib": kib / 1024, "command": _command_line(pid)} for pid, kib in each
                    ]
                peak["pss_kib"] = max(peak["pss_kib"], sum(pss_kib(pid) for pid in tree))
                peak["processes"] = max(peak["processes"], len(tree))
                peak["polls"] += 1
                if stop.wait(0.2):
                    return

        def relay() -> None:
            last = -30.0
            for line in child.stderr:
                stderr_lines.append(line.rstrip("\n"))
                if time.perf_counter() - last >= 30.0:
                    last = time.perf_counter()
                    say(f"10^6 run, {last - start:,.0f} s, tree {peak['now_kib'] / 1024:,.0f} MiB: {line.strip()}")

        def read_stdout() -> None:
            for line in child.stdout:
                stdout_lines.append(line.rstrip("\n"))

        threads = [threading.Thread(target=f, daemon=True) for f in (poll, relay, read_stdout)]
        for thread in threads:
            thread.start()
        code = child.wait()
        wall = time.perf_counter() - start
        stop.set()
        for thread in threads:
            thread.join()
        run_folder = out / _RUN_STUDY_NAME
        parquet = run_folder / "samples.parquet"
        result = {
            "samples": samples,
            "workers": workers,
            "wall_s": wall,
            "exit_code": code,
            "answer": _tail("\n".join(stdout_lines), 1),
            "stderr_tail": _tail("\n".join(stderr_lines)) if code else "",
            "peak_tree_rss_mib": peak["kib"] / 1024,
            "peak_rss_by_process": peak["by_process"],
            "peak_tree_pss_mib": peak["pss_kib"] / 1024,
            "peak_processes": peak["processes"],
            "polls": peak["polls"],
            "run_folder_mib": _folder_mib(run_folder),
            "samples_parquet_mib": parquet.stat().st_size / 2**20 if parquet.exists() else None,
            "provenance": _run_provenance(out),
        }
    say(f"10^6 run: exit {code}, {wall:,.0f} s")
    return result


def format_million(result: dict) -> str:
    """One line (two where the run failed) for :func:`bench_million`."""
    done = result["exit_code"] == 0
    memory = result["peak_tree_rss_mib"]
    verdict = "met" if done and memory < 2048 else "not met"
    line = (
        f"{result['samples']:,}-sample run, {result['workers']} workers: "
        f"{'completed' if done else _failure(result)} in {result['wall_s']:,.0f} s, "
        f"peak memory of the process tree {memory:,.0f} MiB RSS ({result['peak_tree_pss_mib']:,.0f} MiB PSS, "
        f"{result['peak_processes']} processes), "
        f"run folder {result['run_folder_mib']:,.0f} MiB (target: completes, under 2 GiB: {verdict})"
    )
    return line if done else line + "\n  " + result["stderr_tail"].replace("\n", "\n  ")


def _quick_start_command(readme: Path) -> str | None:
    """The first line of the ``bash`` block after the ``## Quick start`` heading."""
    lines = readme.read_text(encoding="utf-8").splitlines()
    try:
        heading = next(i for i, line in enumerate(lines) if line.strip() == "## Quick start")
    except StopIteration:
        return None
    for i in range(heading + 1, len(lines)):
        if lines[i].startswith("## "):
            return None
        if lines[i].strip() == "```bash":
            first = next((line for line in lines[i + 1 :] if line.strip()), "```")
            return None if first.strip().startswith("```") else first.strip()
    return None


def _clean_environment() -> dict[str, str]:
    """This environment without the virtualenv it runs in, as in a fresh shell."""
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    if sys.prefix != sys.base_prefix:  # leave this venv's bin out of PATH, as before `activate`
        own = Path(sys.prefix, "bin").resolve()
        path = [p for p in env.get("PATH", "").split(os.pathsep) if p and Path(p).resolve() != own]
        env["PATH"] = os.pathsep.join(path)
    return env


def bench_quickstart(say=print) -> dict:
    """The README's Quick start main job from a fresh clone, install included [s].

    Clones this checkout (``git clone --quiet``, so its last commit, not uncommitted
    changes) into a temporary folder and runs there, with ``bash -c`` and without this
    process's virtualenv, the first line of the ``bash`` block under ``## Quick start``
    of the clone's README (the venv, ``pip install .``, the numba kernels' first
    compilation and ``montecarlo run studies/csoban2022.toml --workers 2``), timed as a
    whole.

    Parameters
    ----------
    say
        Progress callback (one line before and after), or None.

    Returns
    -------
    dict
        ``command``, ``wall_s``, ``exit_code``, ``answer`` (the last line of stdout),
        ``stderr_tail`` (where it failed), ``report_html`` (whether
        ``reports/csoban2022/report.html`` was written in the clone) and ``clone_s``;
        or ``{"error": ...}`` where this is not a git checkout or its README has no
        Quick start command.
    """
    say = say or _quiet
    try:
        root = subprocess.run(
            ["git", "rev-parse", "--show-toplevel"],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError) as error:
        return {"error": f"not a git checkout ({Path(__file__).resolve().parent}): {error}"}
    with tempfile.TemporaryDirectory(prefix="montecarlo-quickstart-") as folder:
        clone = Path(folder) / "montecarlo"
        start = time.perf_counter()
        cloned = subprocess.run(["git", "clone", "--quiet", root, str(clone)], capture_output=True, text=True)
        clone_s = time.perf_counter() - start
        if cloned.returncode:
            return {"error": f"git clone {root} failed: {_tail(cloned.stderr, 1)}"}
        command = _quick_start_command(clone / "README.md")
        if command is None:
            return {"error": f"{clone / 'README.md'}: no command in a ```bash block under '## Quick start'"}
        say(f"quick start in a fresh clone: {command} ...")
        report = clone / "reports" / "csoban2022" / "report.html"
        start = time.perf_counter()
        done = subprocess.run(
            ["bash", "-c", command], cwd=clone, env=_clean_environment(), capture_output=True, text=True
        )
        wall = time.perf_counter() - start
        result = {
            "command": command,
            "wall_s": wall,
            "exit_code": done.returncode,
            "answer": _tail(done.stdout, 1),
            "stderr_tail": _tail(done.stderr) if done.returncode else "",
            "report_html": report.is_file(),
            "clone_s": clone_s,
        }
    say(f"quick start: exit {done.returncode}, {wall:.0f} s")
    return result


def format_quickstart(result: dict) -> str:
    """One line (two where it failed) for :func:`bench_quickstart`."""
    if "error" in result:
        return f"quick start from a fresh clone: not measured: {result['error']}"
    done = result["exit_code"] == 0 and result["report_html"]
    verdict = "met" if done and result["wall_s"] < 90 else "not met"
    line = (
        f"quick start from a fresh clone, install included: {result['wall_s']:.0f} s, "
        f"{'exit 0' if result['exit_code'] == 0 else _failure(result)}, "
        f"report.html {'written' if result['report_html'] else 'missing'} (target < 90 s: {verdict}); "
        f"answer: {result['answer'] or '(none)'}"
    )
    return line if result["exit_code"] == 0 else line + "\n  " + result["stderr_tail"].replace("\n", "\n  ")


def _table1_samples(study, samples: int):
    """The first ``samples`` errors of the Table 1 drive at IT7/IT7 (seed 1): profile ``(S, z1)``
    and bore ``(S, N_cs)`` [mm], as a run draws them."""
    import numpy as np

    from .mc.sampling import BLOCK, block_generator, draw_block

    pz, bz = study.zones(7, 7)
    blocks = [
        draw_block(block_generator(1, 7, 7, b), BLOCK, 43, 8, pz, bz, study.profile_distribution,
                   study.bore_distribution)
        for b in range(-(-samples // BLOCK))
    ]  # fmt: skip
    return np.concatenate([b.profile for b in blocks])[:samples], np.concatenate([b.bore for b in blocks])[:samples]


def bench_places(samples: int = 2000, exact_samples: int = 16) -> dict:
    """The rigid fast path with every part off its place (docs/model.md §2.4, §6.7): the
    Table 1 drive with 15 µm of designed bore clearance and a 12 µm profile modification (room
    for the places), IT7/IT7, ring pins in a Ø6 µm position zone, the pin circle js5, e ± 2 µm,
    bores Ø6 µm, output pins Ø4 µm, the bolt circle js6: samples/s (2 threads and one), a
    whole engine chunk, and the exact solver's speed and agreement; and the loaded fast path
    on the same samples (500 N·m on a 10 mm face): samples/s and agreement with the loaded
    reference."""
    import dataclasses

    import numba
    import numpy as np

    from .fast.loaded import LoadedSolver
    from .mc.audit import relative_difference
    from .mc.chunks import Chunk, fast_solver, run_chunk, solver_errors
    from .mc.placing import placement_of
    from .mc.sampling import BLOCK
    from .model.kinematics import solve
    from .model.loaded import FIGURES, Load, solve_loaded_or_nan

    base = bench_study(samples)
    drive = dataclasses.replace(base.drive, output=dataclasses.replace(base.drive.output, bore_diameter=22.28))
    study = base.replace(drive=drive, profile_modification=0.012, pin_position=0.006, pin_circle_fit="js5",
                         eccentricity_tolerance=0.002, bore_position=0.006, output_pin_position=0.004,
                         bolt_circle_fit="js6")  # fmt: skip
    solver = fast_solver(study)
    run_chunk(study, solver, Chunk(7, 7, 0, 1, 20))  # every kernel ready
    frame, info = run_chunk(study, solver, Chunk(7, 7, 0, -(-samples // BLOCK), samples))
    profile, bore, _ = solver_errors(study, frame)
    placement = placement_of(study, frame)
    rates = {}
    for parallel, count in ((True, samples), (False, min(samples, 500))):
        solver.parallel = parallel
        times = []
        for _ in range(3):
            start = time.perf_counter()
            solver.solve(profile[:count], bore[:count], placement=placement[:count])
            times.append(time.perf_counter() - start)
        rates[parallel] = count / min(times)
    solver.parallel = True
    start = time.perf_counter()
    run_chunk(study, solver, Chunk(7, 7, 0, -(-samples // BLOCK), samples))
    chunk_rate = samples / (time.perf_counter() - start)
    rows = slice(0, exact_samples)
    start = time.perf_counter()
    exact = solve(study.drive, profile[rows], bore[rows], placement=placement[rows])
    exact_rate = exact_samples / (time.perf_counter() - start)
    largest = {
        name: float(np.nanmax(relative_difference(frame[name].to_numpy()[rows], getattr(exact, name))))
        for name in ("fluctuation_percent", "lost_motion_arcmin", "te_pp_arcsec")
    }
    load = Load(rated_torque_nm=500.0, face_width_mm=10.0)
    loaded = LoadedSolver(study.drive, load, study.profile_limit, place_limit=study.place_limit)
    loaded.solve(profile[:2], bore[:2], placement=placement[:2])  # compiled or loaded from the cache
    start = time.perf_counter()
    figures = loaded.solve(profile, bore, placement=placement)
    loaded_rate = samples / (time.perf_counter() - start)
    reference = solve_loaded_or_nan(study.drive, profile[rows], bore[rows], load, placement=placement[rows])
    loaded_largest = {
        name: float(np.nanmax(relative_difference(figures[name][rows], reference[name]))) for name in FIGURES[:3]
    }
    return {
        "samples": samples, "threads": numba.get_num_threads(), "fast_samples_per_s": rates[True],
        "thread_samples_per_s": rates[False], "chunk_samples_per_s": chunk_rate,
        "handed_over": int(info["fallback"]), "exact_samples": exact_samples, "exact_samples_per_s": exact_rate,
        "largest_difference": largest, "loaded_samples_per_s": loaded_rate,
        "loaded_handed_over": int(np.count_nonzero(figures["loaded_exact"])), "loaded_difference": loaded_largest,
    }  # fmt: skip


def _best_rate(solver, profile, bore, parallel: bool, count: int) -> tuple[float, dict]:
    """Samples/s of ``solver`` over the first ``count`` samples, the best of three, and its result."""
    solver.parallel = parallel
    times, result = [], {}
    for _ in range(3):
        start = time.perf_counter()
        result = solver.solve(profile[:count], bore[:count])
        times.append(time.perf_counter() - start)
    return count / min(times), result


def bench_loaded(samples: int = 4000, reference_samples: int = 16) -> dict:
    """The loaded drive (docs/model.md §8) on Table 1 drive samples at IT7/IT7 with
    per-tooth and per-bore errors, 500 N·m rated on a 10 mm face: the loaded fast path in
    samples/s (2 threads and one), a whole engine chunk with every rigid and loaded figure
    (target 5,000 samples/s), and the reference's speed and agreement."""
    import numba
    import numpy as np

    from .fast.loaded import LoadedSolver
    from .mc.audit import relative_difference
    from .mc.chunks import Chunk, fast_solver, run_chunk
    from .mc.sampling import BLOCK
    from .model.loaded import FIGURES, Load, solve_loaded

    load = Load(rated_torque_nm=500.0, face_width_mm=10.0)
    study = bench_study(samples).replace(load=load)
    profile, bore = _table1_samples(study, samples)
    start = time.perf_counter()
    solver = LoadedSolver(study.drive, load, study.profile_limit)
    build = time.perf_counter() - start
    solver.solve(profile[:2], bore[:2])  # compiled or loaded from the cache
    fast_rate, fast = _best_rate(solver, profile, bore, True, samples)
    thread_rate, _ = _best_rate(solver, profile, bore, False, min(samples, 1000))
    solver.parallel = True
    rigid = fast_solver(study)
    run_chunk(study, rigid, Chunk(7, 7, 0, 1, BLOCK), solver)  # every kernel ready
    times = []
    for _ in range(3):
        start = time.perf_counter()
        frame, _ = run_chunk(study, rigid, Chunk(7, 7, 0, -(-samples // BLOCK), samples), solver)
        times.append(time.perf_counter() - start)
    solve_loaded(study.drive, profile[:1], bore[:1], load)
    start = time.perf_counter()
    reference = solve_loaded(study.drive, profile[:reference_samples], bore[:reference_samples], load)
    reference_rate = reference_samples / (time.perf_counter() - start)
    largest = {
        name: float(np.nanmax(relative_difference(fast[name][:reference_samples], reference[name]))) for name in FIGURES
    }
    return {
        "samples": samples, "threads": numba.get_num_threads(), "table_build_s": build,
        "fast_samples_per_s": fast_rate, "thread_samples_per_s": thread_rate,
        "handed_over": int(np.count_nonzero(fast["loaded_exact"])),
        "chunk_samples_per_s": len(frame) / min(times),
        "finite": bool(all(np.isfinite(frame[name]).all() for name in FIGURES)),
        "reference_samples": reference_samples, "reference_samples_per_s": reference_rate,
        "largest_difference": largest,
        "lost_motion_median": float(np.median(fast["loaded_lost_motion_arcmin"])),
        "stiffness_median": float(np.median(fast["torsional_stiffness_nm_per_arcmin"])),
    }  # fmt: skip
