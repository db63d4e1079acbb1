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

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..analysis.catalogue import catalogue_view
from ..analysis.contributions import sobol_contributions
from ..analysis.decisions import recommend
from ..analysis.overview import analyse_run
from ..analysis.worst import ratio_curves, worst_case_search
from ..errors import RunRefused
from ..io.files import atomic_write, write_text
from ..io.parquet import CHECKPOINT_KEY, write_parquet, write_samples
from ..mc import audit
from ..mc.chunks import Chunk, error_columns, extend, metrics_of, plan, solver_errors
from ..mc.placing import placement_of
from ..mc.study import Study, split_overrides
from ..mc.yields import next_size, passes, summarise
from ..model.loaded import LoadError
from ..model.places import AssemblyError, Placement
from . import executors
from .checkpoints import checkpoint_ok, inputs_digest, prepare_checkpoints
from .lock import Lock
from .records import git_commit, json_default, json_safe, read_json, summary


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
    what_if, swept = split_overrides(study.overrides)
    if what_if:  # a what-if: the values that replaced the file's, as given
        text = (
            "# This run's what-if values replace the file's below (montecarlo run --set):\n"
            + "".join(f"#   --set {o}\n" for o in what_if)
            + text
        )
    if swept:  # one combination of a sweep (docs/model.md §6.8)
        text = f"# This run is the sweep's combination {', '.join(swept)} of the study below.\n" + text
    write_text(folder / "study.toml", text)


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
    fast path, audited against the exact solver, :mod:`montecarlo.mc.audit`) or ``"exact"``
    (every sample through the exact solver).

    Raises
    ------
    RunRefused
        Another run holds the folder, or a complete run of another version of the study
        is there and neither ``force`` nor ``if_changed`` was given. A complete run of
        this very study is not run again (without ``force``): its stored answer is
        returned.
    """
    folder = out / study.name
    say = progress or (lambda message: None)
    exact = solver == "exact"
    with executors.executor(study, workers, scheduler, say, solver) as compute, Lock(folder / ".lock"):
        digest = inputs_digest(study, solver)
        complete = is_complete(folder)
        if complete:
            previous = read_json(folder / "provenance.json")
            if not force and previous.get("inputs") == digest:  # the same study, seed, code: its stored answer
                stored = read_json(folder / "summary.json", missing_ok=True)
                if stored is not None:
                    say(
                        f"{study.name}: unchanged since its complete run of {previous.get('finished')}; its stored "
                        "answer (--force runs it again)"
                    )
                    return RunResult(folder, stored, skipped=True)
                say(f"{folder / 'summary.json'}: damaged or missing; the run's end is computed again")
                complete = False  # the checkpoints are kept: only the end is redone
            elif not force and not if_changed:
                raise RunRefused(
                    f"{folder}: holds a complete run of another version of this study (study, seed, samples or code "
                    "changed); --if-changed runs the new one over it, --out keeps both"
                )
        checkpoints = folder / "chunks"
        stamp = folder / "run.json"
        identity = {
            "inputs": digest, "study": study.digest, "seed": study.seed, "samples": study.samples, "solver": solver,
            "adaptive": [study.until_decided, study.sample_cap],
        }  # fmt: skip
        prepare_checkpoints(checkpoints, stamp, identity, force or complete, say)
        write_text(stamp, json.dumps(identity, indent=2))
        _copy_study(study, folder)
        (folder / "provenance.json").unlink(missing_ok=True)

        started = time.time()
        chunks = plan(study, chunk_samples)
        todo = [c for c in chunks if not checkpoint_ok(checkpoints / f"{c.key}.parquet", digest, c, say)]
        done_before = len(chunks) - len(todo)
        if done_before:
            say(f"{study.name}: resuming, {done_before} of {len(chunks)} chunks already done")

        def store(chunk: Chunk, frame: pd.DataFrame, info: dict) -> None:
            # A chunk is done once this exists; it names its run and itself.
            write_samples(checkpoints / f"{chunk.key}.parquet", frame, {"inputs": digest, "chunk": chunk.key})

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
            total = sum(c.samples for c in chunks)  # an adaptive run's later rounds add chunks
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
        rounds = _until_decided(study, checkpoints, chunks, chunk_samples, digest, compute, finished, say)
        chunks_done = time.time()

        ordered = sorted(chunks, key=lambda c: (c.profile_grade, c.bore_grade, c.first))
        _every_sample_once(
            study, _read(checkpoints, ordered, ["profile_grade", "bore_grade", "sample"]), checkpoints, ordered
        )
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
        write_text(folder / "summary.json", json.dumps(result, indent=2, allow_nan=False, default=json_default))
        finished = time.time()
        provenance = {
            "status": "complete",
            "package_version": __version__,
            "git_commit": git_commit(),
            "python": sys.version.split()[0],
            "study": study.name,
            "study_file": str(study.path),
            "study_sha256": study.digest,
            "overrides": list(study.overrides),
            "adaptive": {"until_decided": study.until_decided, "cap": study.sample_cap, "rounds": rounds},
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
            "audit": json_safe(audited),
        }
        # The report reads provenance.json; the run counts as complete only once it exists.
        if report is not None:
            write_text(folder / "provenance.json", json.dumps({**provenance, "status": "reporting"}, indent=2))
            report(folder)
        write_text(folder / "provenance.json", json.dumps(provenance, indent=2, default=json_default))
        return RunResult(folder, result)


def _decide(study, cells, samples, chosen, checkpoints, chunks, folder, say) -> dict:
    """The analysis of a finished run, its ratio curves and the worst-pattern search."""
    unsolved = sum(c.get("loaded_unsolved") or 0 for c in cells)
    if unsolved:
        say(
            f"{study.name}: {unsolved:,} sampled drives could not be solved under load (a contact past the "
            "line-contact formula: a few pins take the whole torque); they fail every limit. A lower torque or a "
            "wider face carries it"
        )
    say(f"{study.name}: fitting surfaces, allowable tolerances and the quote")
    decisions = analyse_run(study, cells, samples, chosen)
    focus = next(c for c in cells if [c["profile_grade"], c["bore_grade"]] == decisions["focus"])
    worst_profile, worst_bore, worst_ring, worst_places = _worst_errors(study, checkpoints, chunks, focus)
    write_parquet(folder / "curves.parquet", ratio_curves(study, worst_profile, focus, worst_ring, worst_places))
    pg, bg = focus["profile_grade"], focus["bore_grade"]
    say(f"{study.name}: searching the worst error pattern inside the IT{pg}/IT{bg} zones")
    search = worst_case_search(
        study,
        pg,
        bg,
        solver=executors.solver_of(study),
        starts=[(worst_profile, worst_bore, focus["worst_sample"], worst_ring)],
    )
    for metric in ("fluctuation_percent", "lost_motion_arcmin"):
        if metric in search:
            search[metric]["monte_carlo_max"] = focus.get(f"{metric}_max")
    decisions["worst_case"] = search
    say(f"{study.name}: which tolerance the spread comes from (Sobol' indices, IT{pg}/IT{bg})")
    decisions["sobol"] = sobol_contributions(
        study, pg, bg, executors.solver_of(study), loaded=executors.loaded_solver_of(study)
    )
    if study.load is not None:
        say(
            f"{study.name}: the twist curve and the pin loads of IT{pg}/IT{bg}'s drive with the largest loaded "
            "lost motion"
        )
        sample = focus["worst_loaded_sample"]
        profile, bore, ring, placement = _worst_errors(study, checkpoints, chunks, focus, sample)
        try:
            decisions["loaded"] = catalogue_view(study, profile, bore, sample, focus, ring, placement)
        except (LoadError, RuntimeError, AssemblyError) as error:  # the answer stands; the report says why
            decisions["loaded"] = None
            say(f"{study.name}: no twist curve: the loaded reference could not solve sample {sample} ({error})")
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
    compare (:func:`montecarlo.mc.audit.compare`)."""
    from ..mc.sampling import BLOCK

    compared = audit.compared_of(study)
    fast = _read(checkpoints, chunks, [*audit.KEY, *compared, "passed"])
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
            frame = pd.read_parquet(
                checkpoints / f"{chunk.key}.parquet", columns=["sample", *error_columns(study), *compared]
            )
            rows.append(frame[frame["sample"].isin(ids)])
        found = pd.concat(rows, ignore_index=True).sort_values("sample", ignore_index=True)
        profile, bore, ring = solver_errors(study, found)
        exact = audit.solve_exactly(study, profile, bore if bores else None, ring, placement_of(study, found))
        done = chosen.assign(
            **{m: found[m].to_numpy() for m in compared}, **{f"exact_{m}": v for m, v in exact.items()}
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


def _until_decided(study, checkpoints, chunks, chunk_samples, digest, compute, finished, say) -> int:
    """An adaptive run's further rounds (``until_decided``): every combination whose yield
    interval straddles the target gets the next blocks of its own stream, until each is
    decided or has :attr:`Study.sample_cap` samples. Decided on the fast path's verdicts,
    from the checkpoints, so a resumed run takes the same rounds. ``chunks`` grows in
    place; returns the number of rounds."""
    rounds = 0
    while study.until_decided:
        passed = _read(checkpoints, chunks, ["profile_grade", "bore_grade", "sample", "passed"])
        extra, grown = [], []
        for (pg, bg), group in passed.groupby(["profile_grade", "bore_grade"], sort=True):
            size = next_size(study, group)
            if size is not None:
                extra += extend((int(pg), int(bg)), len(group), size, chunk_samples)
                grown.append(f"IT{pg}/IT{bg} {len(group):,} → {size:,}")
        if not extra:
            return rounds
        rounds += 1
        say(f"{study.name}: undecided against the target, more samples (round {rounds}): {', '.join(grown)}")
        chunks += extra
        todo = [c for c in extra if not checkpoint_ok(checkpoints / f"{c.key}.parquet", digest, c, say)]
        compute(todo, finished)
    return rounds


def _every_sample_once(study: Study, samples: pd.DataFrame, checkpoints: Path, chunks: list[Chunk]) -> None:
    """Every combination holds samples ``0 .. n − 1``, each once, ``n`` its chunks' samples."""
    sizes: dict[tuple[int, int], int] = {}
    for c in chunks:
        sizes[(c.profile_grade, c.bore_grade)] = sizes.get((c.profile_grade, c.bore_grade), 0) + c.samples
    for (pg, bg), group in samples.groupby(["profile_grade", "bore_grade"], sort=True):
        ids = np.sort(group["sample"].to_numpy())
        n = sizes.get((int(pg), int(bg)), study.samples)
        if not np.array_equal(ids, np.arange(n)):
            twice = int(np.count_nonzero(np.diff(ids) == 0))
            raise RunRefused(
                f"{checkpoints}: IT{pg}/IT{bg} holds {ids.size} samples ({twice} twice), not samples 0 to "
                f"{n - 1} once each; run with --force to compute the run afresh"
            )


def _audit_line(study: Study, record: dict) -> str:
    largest = record["largest_relative_difference"]
    parts = ", ".join(
        f"{name} {'–' if largest[name] is None else f'{100 * largest[name]:.2g} %'}"
        for name in audit.TOLERANCE
        if name in largest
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
    (:func:`montecarlo.mc.audit.corrections`) were audited and take the exact figures where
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
                for name in metrics_of(study):
                    values = table.column(name).to_numpy().copy()
                    if name in here:
                        values[rows[fix]] = here[name].to_numpy()[fix]
                        table = table.set_column(table.schema.get_field_index(name), name, pa.array(values))
                    columns[name] = values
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
                metrics.append(table.drop_columns(list(error_columns(study))).to_pandas())
        finally:
            if writer is not None:
                writer.close()

    atomic_write(target, write)
    return pd.concat(metrics, ignore_index=True)


def _worst_errors(
    study, checkpoints: Path, chunks: list[Chunk], cell: dict, sample: int | None = None
) -> tuple[list[float], list[float], list[float] | None, Placement | None]:
    """Profile errors, bore clearance errors (with the output pins' shortfalls), the ring
    pins' shortfalls (None where not toleranced) and the parts' places (None: in place) of a
    cell's worst sample (or of ``sample``), as the solvers take them
    (:func:`montecarlo.mc.chunks.solver_errors`), read from the chunk that holds it."""
    from ..mc.sampling import BLOCK

    sample = cell["worst_sample"] if sample is None else sample
    for chunk in chunks:
        if (chunk.profile_grade, chunk.bore_grade) == (cell["profile_grade"], cell["bore_grade"]) and (
            chunk.first * BLOCK <= sample < chunk.first * BLOCK + chunk.samples
        ):
            frame = pd.read_parquet(checkpoints / f"{chunk.key}.parquet", columns=["sample", *error_columns(study)])
            row = frame.loc[frame["sample"] == sample]
            profile, bore, ring = solver_errors(study, row)
            return list(profile[0]), list(bore[0]), None if ring is None else list(ring[0]), placement_of(study, row)
    raise KeyError(f"sample {sample} of IT{cell['profile_grade']}/IT{cell['bore_grade']} is in no chunk")
