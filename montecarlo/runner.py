"""Running studies: run folders, checkpoints, resume, locks and the files of a run.

A run of study ``name`` lives in ``<out>/<name>/``::

    study.toml          copy of the study file
    chunks/*.parquet    one checkpoint per chunk, written atomically (temporary, rename)
    samples.parquet     every sample (errors and metrics)
    results.parquet     one row per grade combination
    curves.parquet      ratio and TE curves of the worst sample and the uniform worst case
    summary.json        the answer (see :func:`summary`)
    provenance.json     version, git commit, seed, study hash, timings, solver check
    report.html, report.pdf

A run killed at any point resumes from its checkpoints with the same command and ends
with the same files as an uninterrupted run. A run folder is locked while a run is in
it; a complete run is not overwritten without ``force``.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import pandas as pd

from . import __version__
from .analysis import analyse_run, ratio_curves, worst_case_search
from .engine import Chunk, fast_solver, plan, recommend, run_chunk, summarise
from .errors import InputError
from .study import Study


def _file_mode() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


_FILE_MODE = _file_mode()


class RunRefused(InputError):
    """The run folder is locked by another run, or holds a complete run (without force)."""


def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(temporary))
        os.chmod(temporary, _FILE_MODE)  # mkstemp makes it private; results are for sharing
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    """Write a text file atomically."""
    _atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))


def write_parquet(path: Path, frame: pd.DataFrame) -> None:
    """Write a Parquet file atomically."""
    _atomic_write(path, lambda p: frame.to_parquet(p, index=False))


class Lock:
    """An exclusive lock file holding the PID; a lock left by a dead process is taken over."""

    def __init__(self, path: Path):
        self.path = path

    def __enter__(self) -> Lock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                if self._holder_alive():
                    raise RunRefused(f"{self.path.parent}: another run is in progress (lock {self.path})") from None
                self.path.unlink(missing_ok=True)  # stale: its process is gone
                continue
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            return self
        raise RunRefused(f"{self.path.parent}: could not take the lock {self.path}")

    def _holder_alive(self) -> bool:
        try:
            pid = int(self.path.read_text().strip())
        except (OSError, ValueError):
            return False
        if pid == os.getpid():
            return True
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def __exit__(self, *exc) -> None:
        self.path.unlink(missing_ok=True)


def git_commit() -> str | None:
    """The commit of the checkout the package runs from, if it is one."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


@dataclass
class RunResult:
    folder: Path
    summary: dict
    skipped: bool = False


def is_complete(folder: Path) -> bool:
    try:
        return json.loads((folder / "provenance.json").read_text())["status"] == "complete"
    except (OSError, ValueError, KeyError):
        return False


def inputs_digest(study: Study) -> str:
    """What decides a run's numbers: the study text and the code version."""
    import hashlib

    return hashlib.sha256(f"{study.digest}\n{__version__}\n{study.seed}\n{study.samples}".encode()).hexdigest()


# One fast solver per worker process, built on first use.
_WORKER_SOLVER: dict = {}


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


def _solver_of(study: Study):
    """This process's fast solver for the study, built once (in a worker, or here)."""
    key = (study.drive, study.profile_limit)
    if key not in _WORKER_SOLVER:
        _tune_malloc()
        _WORKER_SOLVER.clear()
        _WORKER_SOLVER[key] = fast_solver(study)
    return _WORKER_SOLVER[key]


def _solve_chunk(study: Study, chunk: Chunk, parallel: bool = False):
    """One chunk with this process's fast solver: across its threads (``parallel``, for the
    serial path), or in one thread in a worker process (pool or Dask), where the workers
    are the parallelism."""
    solver = _solver_of(study)
    solver.parallel = parallel
    return run_chunk(study, solver, chunk)


@contextmanager
def _executor(study: Study, workers: int, scheduler: str | None, say: Callable[[str], None]):
    """Yields ``compute(chunks, on_result)``: the chunks solved here, in a pool or on Dask.

    A remote scheduler is reached before anything is written, so an unreachable one
    leaves the run folder as it was; a local pool or cluster starts only when there is
    work for it.
    """
    if scheduler is not None:
        from .cluster import client, run_chunks

        with client(scheduler, say=say) as c:
            yield lambda chunks, on_result: run_chunks(c, _solve_chunk, study, chunks, on_result)
        return

    def compute(chunks: list[Chunk], on_result) -> None:
        if workers > 1 and len(chunks) > 1:
            from . import cluster

            if cluster.available():
                from .cluster import client, run_chunks

                with client(None, workers, say=say) as c:
                    run_chunks(c, _solve_chunk, study, chunks, on_result)
                return
            # At most two chunks per worker in flight, taken in plan order: memory stays
            # bounded by the chunk size however many samples the study has.
            with ProcessPoolExecutor(max_workers=workers) as pool:
                pending: deque = deque()
                for chunk in chunks:
                    pending.append((chunk, pool.submit(_solve_chunk, study, chunk)))
                    if len(pending) >= 2 * workers:
                        done, future = pending.popleft()
                        on_result(done, future.result())
                while pending:
                    done, future = pending.popleft()
                    on_result(done, future.result())
            return
        for chunk in chunks:
            on_result(chunk, _solve_chunk(study, chunk, parallel=True))

    yield compute


def run_study(
    study: Study,
    out: Path,
    *,
    workers: int = 1,
    force: bool = False,
    if_changed: bool = False,
    chunk_samples: int = 2500,
    progress: Callable[[str], None] | None = None,
    report: Callable[[Path], None] | None = None,
    scheduler: str | None = None,
) -> RunResult:
    """Run (or resume) a study into ``out/<name>/``.

    Chunks run in this process (``workers=1``), in a local pool of ``workers`` processes
    (a local Dask cluster where Dask is installed), or on the Dask cluster at
    ``scheduler``; the numbers are the same in every case.

    Raises
    ------
    RunRefused
        Another run holds the folder, or a complete run is there and neither ``force``
        nor ``if_changed`` was given.
    """
    folder = out / study.name
    say = progress or (lambda message: None)
    with _executor(study, workers, scheduler, say) as compute, Lock(folder / ".lock"):
        if is_complete(folder):
            previous = json.loads((folder / "provenance.json").read_text())
            if if_changed and previous.get("inputs") == inputs_digest(study):
                say(f"{study.name}: unchanged since its complete run of {previous.get('finished')}; skipped")
                return RunResult(folder, json.loads((folder / "summary.json").read_text()), skipped=True)
            if not force and not if_changed:
                raise RunRefused(f"{folder}: holds a complete run of this study; use --force to run it again")
        checkpoints = folder / "chunks"
        stamp = folder / "run.json"
        identity = {"inputs": inputs_digest(study), "study": study.digest, "seed": study.seed, "samples": study.samples}
        if checkpoints.exists():
            try:
                previous = json.loads(stamp.read_text())
            except (OSError, ValueError):
                previous = None
            if previous != identity or force or is_complete(folder):
                shutil.rmtree(checkpoints)  # another study, seed or size: start afresh
        checkpoints.mkdir(parents=True, exist_ok=True)
        write_text(stamp, json.dumps(identity, indent=2))
        write_text(folder / "study.toml", study.text)
        (folder / "provenance.json").unlink(missing_ok=True)

        started = time.time()
        chunks = plan(study, chunk_samples)
        todo = [c for c in chunks if not (checkpoints / f"{c.key}.parquet").exists()]
        done_before = len(chunks) - len(todo)
        if done_before:
            say(f"{study.name}: resuming, {done_before} of {len(chunks)} chunks already done")
        checks: dict[str, dict] = {}
        for path in checkpoints.glob("*.check.json"):
            checks[path.name.removesuffix(".check.json")] = json.loads(path.read_text())

        def store(chunk: Chunk, frame: pd.DataFrame, check: dict) -> None:
            # The check first: a chunk counts as done once its samples are there.
            write_text(checkpoints / f"{chunk.key}.check.json", json.dumps(check))
            write_parquet(checkpoints / f"{chunk.key}.parquet", frame)
            checks[chunk.key] = check

        total = sum(c.samples for c in chunks)
        done = sum(c.samples for c in chunks if c not in todo)
        clock = time.time()
        computed = 0
        finished_keys = {c.key for c in chunks if c not in todo}

        def tick(chunk: Chunk) -> None:
            nonlocal done, computed
            finished_keys.add(chunk.key)
            done += chunk.samples
            computed += chunk.samples
            rate = computed / max(time.time() - clock, 1e-9)
            eta = (total - done) / rate if rate > 0 else float("inf")
            cell = [c for c in chunks if (c.profile_grade, c.bore_grade) == (chunk.profile_grade, chunk.bore_grade)]
            cell_done = sum(c.samples for c in cell if c.key in finished_keys)
            cell_total = sum(c.samples for c in cell)
            filled = round(20 * cell_done / cell_total)
            say(
                f"{study.name}: IT{chunk.profile_grade}/IT{chunk.bore_grade} [{'#' * filled}{'.' * (20 - filled)}] "
                f"{cell_done:,}/{cell_total:,}; all {done:,}/{total:,} samples, {rate:,.0f} samples/s, "
                f"ETA {eta:,.0f} s"
            )

        def finished(chunk: Chunk, result: tuple) -> None:
            store(chunk, *result)
            tick(chunk)

        compute(todo, finished)

        # One chunk at a time into samples.parquet; only the metrics stay in memory.
        ordered = sorted(chunks, key=lambda c: (c.profile_grade, c.bore_grade, c.first))
        samples = _gather(checkpoints, ordered, folder / "samples.parquet")
        cells = summarise(study, samples)
        chosen, reason = recommend(study, cells)
        decisions = _decide(study, cells, samples, chosen, checkpoints, ordered, folder, say)
        result = summary(study, cells, chosen, reason, decisions)
        write_parquet(folder / "results.parquet", pd.DataFrame(cells))
        write_text(folder / "summary.json", json.dumps(result, indent=2, allow_nan=False, default=_json_default))
        finished = time.time()
        discrepancy = {
            name: max((c.get(name, 0.0) for c in checks.values()), default=0.0)
            for name in ("fluctuation_percent", "lost_motion_arcmin")
        }
        provenance = {
            "status": "complete",
            "package_version": __version__,
            "git_commit": git_commit(),
            "python": sys.version.split()[0],
            "study": study.name,
            "study_file": str(study.path),
            "study_sha256": study.digest,
            "inputs": inputs_digest(study),
            "seed": study.seed,
            "samples_per_combination": study.samples,
            "started": datetime.fromtimestamp(started, UTC).isoformat(timespec="seconds"),
            "finished": datetime.fromtimestamp(finished, UTC).isoformat(timespec="seconds"),
            "wall_time_s": round(finished - started, 2),
            "chunks": len(chunks),
            "chunks_resumed": done_before,
            "workers": workers,
            "solver_check": {
                "samples": sum(c.get("samples", 0) for c in checks.values()),
                "largest_relative_difference": discrepancy,
            },
        }
        # The report reads provenance.json; the run counts as complete only once it exists.
        if report is not None:
            write_text(folder / "provenance.json", json.dumps({**provenance, "status": "reporting"}, indent=2))
            report(folder)
        write_text(folder / "provenance.json", json.dumps(provenance, indent=2, default=_json_default))
        return RunResult(folder, result)


ERRORS = ("profile_error_mm", "bore_error_mm")


def _decide(study, cells, samples, chosen, checkpoints, chunks, folder, say) -> dict:
    """The analysis of a finished run, its ratio curves and the worst-pattern search."""
    say(f"{study.name}: fitting surfaces, allowable tolerances and the quote")
    decisions = analyse_run(study, cells, samples, chosen)
    focus = next(c for c in cells if [c["profile_grade"], c["bore_grade"]] == decisions["focus"])
    worst_profile, worst_bore = _worst_errors(checkpoints, chunks, focus)
    write_parquet(folder / "curves.parquet", ratio_curves(study, worst_profile, focus))
    pg, bg = focus["profile_grade"], focus["bore_grade"]
    say(f"{study.name}: searching the worst error pattern inside the IT{pg}/IT{bg} zones")
    search = worst_case_search(
        study, pg, bg, solver=_solver_of(study), starts=[(worst_profile, worst_bore, focus["worst_sample"])]
    )
    for metric in ("fluctuation_percent", "lost_motion_arcmin"):
        if metric in search:
            search[metric]["monte_carlo_max"] = focus.get(f"{metric}_max")
    decisions["worst_case"] = search
    return decisions


def _gather(checkpoints: Path, chunks: list[Chunk], target: Path) -> pd.DataFrame:
    """Write the chunks' samples into ``target`` in order, one chunk in memory at a time.

    Returns every column but the sampled errors (the per-tooth lists are most of the
    bytes), which is all the summary needs.
    """
    import pyarrow.parquet as pq

    metrics: list[pd.DataFrame] = []

    def write(path: Path) -> None:
        writer = None
        try:
            for chunk in chunks:
                table = pq.read_table(checkpoints / f"{chunk.key}.parquet")
                if writer is None:
                    writer = pq.ParquetWriter(path, table.schema)
                writer.write_table(table)
                metrics.append(table.drop_columns(list(ERRORS)).to_pandas())
        finally:
            if writer is not None:
                writer.close()

    _atomic_write(target, write)
    return pd.concat(metrics, ignore_index=True)


def _worst_errors(checkpoints: Path, chunks: list[Chunk], cell: dict) -> tuple[list[float], list[float]]:
    """Profile and bore errors of a cell's worst sample, read from the chunk that holds it."""
    from .sampling import BLOCK

    sample = cell["worst_sample"]
    for chunk in chunks:
        if (chunk.profile_grade, chunk.bore_grade) == (cell["profile_grade"], cell["bore_grade"]) and (
            chunk.first * BLOCK <= sample < chunk.first * BLOCK + chunk.samples
        ):
            frame = pd.read_parquet(checkpoints / f"{chunk.key}.parquet", columns=["sample", *ERRORS])
            row = frame.loc[frame["sample"] == sample].iloc[0]
            return list(row["profile_error_mm"]), list(row["bore_error_mm"])
    raise KeyError(f"sample {sample} of IT{cell['profile_grade']}/IT{cell['bore_grade']} is in no chunk")


def _json_default(value):
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _json_safe(value):
    """JSON-ready: NaN as null, infinities as "inf"/"-inf", numpy scalars and arrays as Python."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if hasattr(value, "tolist"):
        return _json_safe(value.tolist())
    if isinstance(value, float):
        if value != value:
            return None
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
    return value


def summary(
    study: Study, cells: list[dict], chosen: dict | None, reason: str | None, decisions: dict | None = None
) -> dict:
    """``summary.json``: the study, its cells and the recommendation (or why there is none)."""
    return {
        "study": study.name,
        "title": study.title,
        "seed": study.seed,
        "samples": study.samples,
        "limits": {
            "fluctuation_percent": study.limits.fluctuation_percent,
            "lost_motion_arcmin": study.limits.lost_motion_arcmin,
            "target_yield": study.limits.target_yield,
            "confidence": study.limits.confidence,
        },
        "yield_interval": {
            "method": "wilson" if study.sampling == "random" else "student t over scrambled Sobol' replicates",
            "confidence": study.limits.confidence,
        },
        "sampling": study.sampling,
        "cells": _json_safe(cells),
        "recommended": _json_safe(chosen),
        **({"reason": reason} if chosen is None else {}),
        **({"analysis": _json_safe(decisions)} if decisions is not None else {}),
    }
