"""Running studies: run folders, checkpoints, resume, locks and the files of a run.

A run of study ``name`` lives in ``<out>/<name>/``::

    study.toml          copy of the study file
    chunks/*.parquet    one checkpoint per chunk, written atomically (temporary, rename)
    chunks/audit/*.parquet  the audited samples of each combination, fast and exact figures
    samples.parquet     every sample (errors and metrics)
    results.parquet     one row per grade combination
    curves.parquet      ratio and TE curves of the worst sample and the uniform worst case
    summary.json        the answer (see :func:`summary`)
    provenance.json     version, git commit, seed, study hash, timings, the audit
    report.html, report.pdf

A run killed at any point resumes from its checkpoints with the same command and ends
with the same files as an uninterrupted run. A run folder is locked while a run is in
it; a complete run is not overwritten without ``force``.
"""

from __future__ import annotations

import functools
import json
import os
import shutil
import subprocess
import sys
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from . import __version__, audit
from .analysis import analyse_run, ratio_curves, worst_case_search
from .engine import METRICS, Chunk, fast_solver, passes, plan, recommend, run_chunk, summarise
from .errors import InputError
from .files import atomic_write, write_text
from .study import Study


class RunRefused(InputError):
    """The run folder is locked by another run, or holds a complete run (without force)."""


def write_parquet(path: Path, frame: pd.DataFrame, stamp: dict | None = None) -> None:
    """Write a Parquet file atomically; ``stamp`` goes into its metadata (:data:`CHECKPOINT_KEY`)."""
    import pyarrow as pa

    _write_table(path, pa.Table.from_pandas(frame, preserve_index=False), stamp)


def write_samples(path: Path, frame: pd.DataFrame, stamp: dict | None = None) -> None:
    """:func:`write_parquet` for a chunk's samples, the sampled errors as fixed-size lists
    (one value per lobe, per bore): arrow builds those from one array, eight times faster
    than from a list of arrays."""
    import pyarrow as pa

    table = pa.Table.from_pandas(frame.drop(columns=list(ERRORS)), preserve_index=False)
    for name in ERRORS:  # back in the frame's column order
        values = np.stack(frame[name].to_numpy()) if len(frame) else np.empty((0, 0))
        width = values.shape[1]
        column = (
            pa.FixedSizeListArray.from_arrays(pa.array(values.ravel(), pa.float64()), width)
            if width
            else pa.array([[] for _ in range(len(frame))], pa.list_(pa.float64()))
        )
        table = table.add_column(frame.columns.get_loc(name), name, column)
    _write_table(path, table, stamp)


def _write_table(path: Path, table, stamp: dict | None) -> None:
    import pyarrow.parquet as pq

    if stamp is not None:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), CHECKPOINT_KEY: json.dumps(stamp)})
    atomic_write(path, lambda p: pq.write_table(table, p))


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
    except (OSError, ValueError, KeyError, TypeError):
        return False


EMPIRICAL_KEYS = ("empirical_profile", "empirical_bore")


def _copy_study(study: Study, folder: Path) -> None:
    """The study file into the run folder, with the measured values its empirical
    distributions use (``inputs/``, as read, so exactly what the run's identity hashed):
    the run folder alone rebuilds its report, the copy naming its own inputs."""
    import re

    text = study.text
    for key, distribution in zip(EMPIRICAL_KEYS, (study.profile_distribution, study.bore_distribution), strict=True):
        if distribution.kind != "empirical":
            continue
        csv = "fraction\n" + "".join(f"{value!r}\n" for value in distribution.fractions)
        write_text(folder / "inputs" / f"{key}.csv", csv)
        # The key's line points at the copy; a study that writes it another way (a dotted
        # key, an inline table) keeps its text, and the report needs the original file.
        text = re.sub(
            rf"^(\s*{key}\s*=\s*)(\"[^\"\n]*\"|'[^'\n]*')", rf'\g<1>"inputs/{key}.csv"', text, count=1, flags=re.M
        )
    write_text(folder / "study.toml", text)


def _read_json(path: Path, missing_ok: bool = False) -> dict | None:
    """A JSON object from ``path``; None where it is missing or damaged (``missing_ok``)."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(value, dict):
            return value
    except (OSError, ValueError):
        pass
    if missing_ok:
        return None
    raise RunRefused(f"{path}: missing or damaged; run with --force to compute the run afresh")


CHECKPOINT_KEY = b"montecarlo"  # the Parquet metadata naming a checkpoint's run and chunk


def _prepare_checkpoints(checkpoints: Path, stamp: Path, identity: dict, afresh: bool, say) -> None:
    """Keep the checkpoints of this run; discard those of another only when asked to.

    ``afresh`` (``--force``, or a complete run being run again): every checkpoint goes,
    and the run says so. Otherwise checkpoints of another run (another study, seed,
    size, solver or code) are refused, naming what differs, rather than deleted.
    """
    if not checkpoints.exists():
        return
    files = sorted(checkpoints.glob("*.parquet"))
    previous = _read_json(stamp, missing_ok=True)
    if afresh or previous == identity or not files:
        if afresh and files:
            say(f"{checkpoints}: discarding the {len(files)} checkpoints of the previous run")
        if afresh or not files:
            shutil.rmtree(checkpoints)
        return
    if previous is None:
        why = f"{stamp.name} is missing or damaged"
    else:
        changed = [
            f"{key} {previous.get(key)} → {identity[key]}" for key in ("samples", "seed", "solver")
            if previous.get(key) != identity[key]
        ]  # fmt: skip
        if previous.get("study") != identity["study"]:
            changed.append("the study file changed")
        if not changed:
            changed.append("the code, its settings or a file the study reads changed")
        why = ", ".join(changed)
    raise RunRefused(
        f"{checkpoints.parent}: holds {len(files)} checkpoints of another run ({why}); run with --force to "
        "discard them, or give another --out"
    )


def _checkpoint_ok(path: Path, digest: str, chunk: Chunk, say) -> bool:
    """Whether ``path`` is this run's checkpoint of ``chunk``; a damaged or foreign one is
    removed (and computed again), with a word."""
    import pyarrow.parquet as pq

    if not path.exists():
        return False
    try:
        meta = pq.read_schema(path).metadata or {}
        stamp = json.loads(meta.get(CHECKPOINT_KEY, b"{}"))
        rows = pq.ParquetFile(path).metadata.num_rows
        ours = stamp == {"inputs": digest, "chunk": chunk.key}
        ok = ours and rows == chunk.samples
        why = "written with another --chunk-samples" if ours else "damaged or not this run's"
    except Exception:  # pyarrow raises several kinds on a truncated file
        ok, why = False, "damaged or not this run's"
    if not ok:
        say(f"{path}: {why}; computed again")
        path.unlink()
    return ok


def inputs_digest(study: Study, solver: str = "fast") -> str:
    """A run's identity: everything that can change its numbers.

    The study's text, its distributions as read (an ``empirical`` one with every measured
    value, so rewriting a referenced CSV changes the identity), seed and samples, the
    solver, the package version, and the settings of the fast path's tables and of the
    audit. Resume, ``--if-changed`` and every checkpoint are keyed by it.
    """
    import hashlib

    from . import fastpath
    from .perturbation import PerturbationSolver

    settings = {
        "version": __version__,
        "study": study.digest,
        "distributions": [asdict(study.profile_distribution), asdict(study.bore_distribution)],  # fractions too
        "seed": study.seed,
        "samples": study.samples,
        "solver": solver,
        "fast_path": [fastpath.LEVELS, fastpath.BLOCK_STEPS, fastpath.MARGIN, fastpath.ROOT_STEPS,
                      PerturbationSolver.ANGLES_PER_PITCH, PerturbationSolver.exact_angles_per_pitch],
        "audit": [audit.TOLERANCE, audit.BAND, audit.CAP, audit.CAP_CLEAR, audit.RANDOM],
    }  # fmt: skip
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()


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


def _solve_chunk(study: Study, chunk: Chunk, parallel: bool = False, exact: bool = False):
    """One chunk with this process's fast solver: across its threads (``parallel``, for the
    serial path), or in one thread in a worker process (pool or Dask), where the workers
    are the parallelism. ``exact``: every sample through the exact solver instead."""
    if not parallel:  # a worker process: one thread for every kernel
        import numba

        numba.set_num_threads(1)
    if exact:
        return run_chunk(study, None, chunk)
    solver = _solver_of(study)
    solver.parallel = parallel
    return run_chunk(study, solver, chunk)


@contextmanager
def _executor(study: Study, workers: int, scheduler: str | None, say: Callable[[str], None], solver: str = "fast"):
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
    solver: str = "fast",
) -> RunResult:
    """Run (or resume) a study into ``out/<name>/``.

    Chunks run in this process (``workers=1``), in a local pool of ``workers`` processes
    (a local Dask cluster where Dask is installed), or on the Dask cluster at
    ``scheduler``; the numbers are the same in every case. ``solver``: ``"fast"`` (the
    fast path, audited against the exact solver, :mod:`montecarlo.audit`) or ``"exact"``
    (every sample through the exact solver).

    Raises
    ------
    RunRefused
        Another run holds the folder, or a complete run is there and neither ``force``
        nor ``if_changed`` was given.
    """
    folder = out / study.name
    say = progress or (lambda message: None)
    exact = solver == "exact"
    with _executor(study, workers, scheduler, say, solver) as compute, Lock(folder / ".lock"):
        digest = inputs_digest(study, solver)
        complete = is_complete(folder)
        if complete:
            previous = _read_json(folder / "provenance.json")
            if if_changed and previous.get("inputs") == digest:
                stored = _read_json(folder / "summary.json", missing_ok=True)
                if stored is not None:
                    say(f"{study.name}: unchanged since its complete run of {previous.get('finished')}; skipped")
                    return RunResult(folder, stored, skipped=True)
                say(f"{folder / 'summary.json'}: damaged or missing; the run's end is computed again")
                complete = False  # the checkpoints are kept: only the end is redone
            elif not force and not if_changed:
                raise RunRefused(f"{folder}: holds a complete run of this study; use --force to run it again")
        checkpoints = folder / "chunks"
        stamp = folder / "run.json"
        identity = {
            "inputs": digest, "study": study.digest, "seed": study.seed, "samples": study.samples, "solver": solver,
        }  # fmt: skip
        _prepare_checkpoints(checkpoints, stamp, identity, force or complete, say)
        write_text(stamp, json.dumps(identity, indent=2))
        _copy_study(study, folder)
        (folder / "provenance.json").unlink(missing_ok=True)

        started = time.time()
        chunks = plan(study, chunk_samples)
        todo = [c for c in chunks if not _checkpoint_ok(checkpoints / f"{c.key}.parquet", digest, c, say)]
        done_before = len(chunks) - len(todo)
        if done_before:
            say(f"{study.name}: resuming, {done_before} of {len(chunks)} chunks already done")

        def store(chunk: Chunk, frame: pd.DataFrame, info: dict) -> None:
            # A chunk is done once this exists; it names its run and itself.
            write_samples(checkpoints / f"{chunk.key}.parquet", frame, {"inputs": digest, "chunk": chunk.key})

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
        chunks_done = time.time()

        ordered = sorted(chunks, key=lambda c: (c.profile_grade, c.bore_grade, c.first))
        _every_sample_once(study, _read(checkpoints, ordered, ["profile_grade", "bore_grade", "sample"]), checkpoints)
        if exact:
            audited, fixes = {"solver": "exact", "samples": 0}, None
        else:
            compared = _audit(study, checkpoints, ordered, say, digest)
            audited = {"solver": "fast", **audit.verdict(study, compared, str(folder))}
            fixes = audit.corrections(compared)
            say(_audit_line(study, audited))
        audit_done = time.time()
        # One chunk at a time into samples.parquet; only the metrics stay in memory.
        samples = _gather(checkpoints, ordered, folder / "samples.parquet", study, fixes)
        cells = summarise(study, samples)
        chosen, reason = recommend(study, cells)
        decisions = _decide(study, cells, samples, chosen, checkpoints, ordered, folder, say)
        result = summary(study, cells, chosen, reason, decisions)
        write_parquet(folder / "results.parquet", pd.DataFrame(cells))
        write_text(folder / "summary.json", json.dumps(result, indent=2, allow_nan=False, default=_json_default))
        finished = time.time()
        provenance = {
            "status": "complete",
            "package_version": __version__,
            "git_commit": git_commit(),
            "python": sys.version.split()[0],
            "study": study.name,
            "study_file": str(study.path),
            "study_sha256": study.digest,
            "inputs": digest,
            "seed": study.seed,
            "samples_per_combination": study.samples,
            "started": datetime.fromtimestamp(started, UTC).isoformat(timespec="seconds"),
            "finished": datetime.fromtimestamp(finished, UTC).isoformat(timespec="seconds"),
            "wall_time_s": round(finished - started, 2),
            "stage_s": {
                "chunks": round(chunks_done - started, 2),
                "audit": round(audit_done - chunks_done, 2),
                "analysis": round(finished - audit_done, 2),
            },
            "chunks": len(chunks),
            "chunks_resumed": done_before,
            "workers": workers,
            "fallback_samples": int(samples["exact"].sum()) if not exact else 0,
            "audit": _json_safe(audited),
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


def _read(checkpoints: Path, chunks: list[Chunk], columns: list[str]) -> pd.DataFrame:
    """Some columns of every chunk's samples, in the chunks' order."""
    return pd.concat(
        [pd.read_parquet(checkpoints / f"{c.key}.parquet", columns=columns) for c in chunks], ignore_index=True
    )


def _audited(path: Path, stamp: dict, chosen: pd.DataFrame) -> pd.DataFrame | None:
    """A combination's stored audit, where it is this run's and of these samples."""
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
        if json.loads((table.schema.metadata or {}).get(CHECKPOINT_KEY, b"{}")) != stamp:
            return None
        done = table.to_pandas()
        return done if done[[*audit.KEY, "reason"]].equals(chosen) else None
    except Exception:  # missing, truncated or foreign: solved again
        return None


def _audit(
    study: Study, checkpoints: Path, chunks: list[Chunk], say: Callable[[str], None], digest: str
) -> pd.DataFrame:
    """Select the samples to audit from every sample's fast figures, solve them exactly
    (each combination's once: ``chunks/audit/IT<p>-IT<b>.parquet``, kept for a resume) and
    compare (:func:`montecarlo.audit.compare`)."""
    from .sampling import BLOCK

    fast = _read(checkpoints, chunks, [*audit.KEY, *audit.COMPARED, "passed"])
    selection = audit.select(study, fast)
    del fast
    bores = study.drive.output is not None
    parts, solved, clock = [], 0, time.time()
    say(f"{study.name}: auditing {len(selection):,} samples against the exact solver")
    for (pg, bg), chosen in selection.groupby(["profile_grade", "bore_grade"], sort=True):
        chosen = chosen.reset_index(drop=True)
        path = checkpoints / "audit" / f"IT{pg}-IT{bg}.parquet"
        stamp = {"inputs": digest, "chunk": f"audit-IT{pg}-IT{bg}"}
        done = _audited(path, stamp, chosen)
        if done is not None:
            parts.append(done)
            continue
        ids = set(chosen["sample"].tolist())
        rows = []
        for chunk in chunks:
            if (chunk.profile_grade, chunk.bore_grade) != (pg, bg):
                continue
            span = range(chunk.first * BLOCK, chunk.first * BLOCK + chunk.samples)
            if not ids.intersection(span):
                continue
            frame = pd.read_parquet(checkpoints / f"{chunk.key}.parquet", columns=["sample", *ERRORS, *audit.COMPARED])
            rows.append(frame[frame["sample"].isin(ids)])
        found = pd.concat(rows, ignore_index=True).sort_values("sample", ignore_index=True)
        profile = np.stack(found["profile_error_mm"].to_numpy())
        bore = np.stack(found["bore_error_mm"].to_numpy()) if bores else None
        exact = audit.solve_exactly(study, profile, bore)
        done = chosen.assign(
            **{m: found[m].to_numpy() for m in audit.COMPARED}, **{f"exact_{m}": v for m, v in exact.items()}
        )
        write_parquet(path, done, stamp)
        parts.append(done)
        solved += len(done)
        if time.time() - clock > 10:
            clock = time.time()
            say(f"{study.name}: audit: IT{pg}/IT{bg} done, {solved:,} samples solved exactly")
    compared = audit.compare(pd.concat(parts, ignore_index=True))
    compared.attrs["near_limit"] = selection.attrs["near_limit"]
    return compared


def _every_sample_once(study: Study, samples: pd.DataFrame, checkpoints: Path) -> None:
    """Every combination holds samples ``0 .. samples − 1``, each once."""
    expected = np.arange(study.samples)
    for (pg, bg), group in samples.groupby(["profile_grade", "bore_grade"], sort=True):
        ids = np.sort(group["sample"].to_numpy())
        if not np.array_equal(ids, expected):
            twice = int(np.count_nonzero(np.diff(ids) == 0))
            raise RunRefused(
                f"{checkpoints}: IT{pg}/IT{bg} holds {ids.size} samples ({twice} twice), not samples 0 to "
                f"{study.samples - 1} once each; run with --force to compute the run afresh"
            )


def _audit_line(study: Study, record: dict) -> str:
    largest = record["largest_relative_difference"]
    parts = ", ".join(
        f"{name} {'–' if largest[name] is None else f'{100 * largest[name]:.2g} %'}" for name in audit.TOLERANCE
    )
    return (
        f"{study.name}: audit: {record['samples']:,} samples re-solved exactly "
        f"({', '.join(f'{k} {v}' for k, v in record['reasons'].items())}), each taking the exact figures; "
        f"{record['disagreements']} disagreed beyond the fast path's accuracy, {record['verdicts_changed']} changed "
        f"pass or fail; largest difference {parts}"
    )


def _gather(
    checkpoints: Path, chunks: list[Chunk], target: Path, study: Study | None = None, fixes: pd.DataFrame | None = None
) -> pd.DataFrame:
    """Write the chunks' samples into ``target`` in order, one chunk in memory at a time,
    with the audit's columns ``audited`` and ``corrected``: the samples in ``fixes``
    (:func:`montecarlo.audit.corrections`) were audited and take the exact figures where
    the exact solver solved them (and their verdict again); ``corrected`` ones had
    disagreed beyond the fast path's stated accuracy.

    Returns every column but the sampled errors (the per-tooth lists are most of the
    bytes), which is all the summary needs.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    metrics: list[pd.DataFrame] = []
    by_cell = {} if fixes is None else {key: group for key, group in fixes.groupby(["profile_grade", "bore_grade"])}

    def amend(chunk: Chunk, table: pa.Table) -> pa.Table:
        sample = table.column("sample").to_numpy()
        audited, corrected = np.zeros(len(sample), bool), np.zeros(len(sample), bool)
        cell = by_cell.get((chunk.profile_grade, chunk.bore_grade))
        if cell is not None:
            here = cell[(cell["sample"] >= sample[0]) & (cell["sample"] <= sample[-1])]
            rows = np.searchsorted(sample, here["sample"].to_numpy())
            audited[rows] = True
            corrected[rows[here["corrected"].to_numpy()]] = True
            fix = here["exact"].to_numpy()  # every sample the exact solver solved takes its figures
            if fix.any():
                columns = {}
                for name in METRICS:
                    values = table.column(name).to_numpy().copy()
                    values[rows[fix]] = here[name].to_numpy()[fix]
                    columns[name] = values
                    table = table.set_column(table.schema.get_field_index(name), name, pa.array(values))
                verdict = passes(study, pd.DataFrame(columns))
                table = table.set_column(table.schema.get_field_index("passed"), "passed", pa.array(verdict))
        return table.append_column("audited", pa.array(audited)).append_column("corrected", pa.array(corrected))

    def write(path: Path) -> None:
        writer = None
        try:
            for chunk in chunks:
                table = amend(chunk, pq.read_table(checkpoints / f"{chunk.key}.parquet"))
                if writer is None:
                    writer = pq.ParquetWriter(path, table.schema)
                writer.write_table(table)
                metrics.append(table.drop_columns(list(ERRORS)).to_pandas())
        finally:
            if writer is not None:
                writer.close()

    atomic_write(target, write)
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
