"""The Monte Carlo engine: chunks of samples through the fast solver, summarised.

A chunk is a whole number of random-number blocks (:data:`montecarlo.sampling.BLOCK`) of
one grade combination. Its samples are solved by the tabulated fast path
(:class:`montecarlo.perturbation.PerturbationSolver`). Everything a chunk returns depends
only on the study, the seed and the chunk's blocks, so results do not depend on chunk
size, order or workers. The fast path is audited against the exact solver once every
chunk is done (:mod:`montecarlo.audit`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import proportion_confint

from .kinematics import solve_or_nan
from .perturbation import PerturbationSolver
from .sampling import BLOCK, block_generator, draw_block
from .study import Study

METRICS = ("fluctuation_percent", "te_pp_arcsec", "lost_motion_arcmin", "phi0_rad", "dphi_rad")
SOLVE_BATCH = 5000  # samples through the fast solver at once (its output is 56 bytes a sample)


@dataclass(frozen=True)
class Chunk:
    """Blocks ``first .. first + blocks − 1`` of one grade combination."""

    profile_grade: int
    bore_grade: int
    first: int
    blocks: int
    samples: int  # samples in this chunk (the last chunk of a combination may be short)

    @property
    def key(self) -> str:
        return f"IT{self.profile_grade}-IT{self.bore_grade}-{self.first:06d}"


def plan(study: Study, chunk_samples: int = 5 * BLOCK) -> list[Chunk]:
    """All chunks of a study, combination by combination, ``chunk_samples`` rounded to blocks."""
    blocks_per_chunk = max(1, round(chunk_samples / BLOCK))
    total_blocks = math.ceil(study.samples / BLOCK)
    chunks = []
    for pg in study.profile_grades:
        for bg in study.bore_grades:
            for first in range(0, total_blocks, blocks_per_chunk):
                blocks = min(blocks_per_chunk, total_blocks - first)
                samples = min(study.samples, (first + blocks) * BLOCK) - first * BLOCK
                chunks.append(Chunk(pg, bg, first, blocks, samples))
    return chunks


def fast_solver(study: Study) -> PerturbationSolver:
    """The study's fast solver (tables for its drive and its largest profile and bore errors)."""
    bore = max(study.zones(pg, bg)[1] for pg in study.profile_grades for bg in study.bore_grades)
    return PerturbationSolver(study.drive, study.profile_limit, bore_limit=bore)


def run_chunk(study: Study, solver: PerturbationSolver | None, chunk: Chunk) -> tuple[pd.DataFrame, dict]:
    """Sample and solve one chunk: by the fast solver, or by the exact solver (``None``).

    Returns
    -------
    samples : pandas.DataFrame
        One row per sample: ``sample`` (id within its combination), the grades, the
        sampled ``profile_error_mm`` (z1 values, lobe order) and ``bore_error_mm`` (one
        per bore, bore order), the metrics, ``exact`` (solved by the exact solver) and
        ``passed``.
    info : dict
        ``fallback``: samples the fast solver handed to the exact solver.

    The run-time audit of the fast path against the exact solver is a stage of its own,
    after every chunk (:mod:`montecarlo.audit`): what it audits depends on all samples.
    """
    drive = study.drive
    profile_zone, bore_zone = study.zones(chunk.profile_grade, chunk.bore_grade)
    bores = drive.output.output_pins if drive.output is not None else 0
    profiles, clearances, ids = [], [], []
    for block in range(chunk.first, chunk.first + chunk.blocks):
        generator = block_generator(study.seed, chunk.profile_grade, chunk.bore_grade, block)
        errors = draw_block(
            generator, BLOCK, drive.z1, bores, profile_zone, bore_zone, study.profile_distribution,
            study.bore_distribution, study.tooth_to_tooth, study.profile_modification, study.sampling,
        )  # fmt: skip
        profiles.append(errors.profile)
        clearances.append(errors.bore)
        ids.append(block * BLOCK + np.arange(BLOCK))
    profile = np.concatenate(profiles)[: chunk.samples]
    clearance = np.concatenate(clearances)[: chunk.samples]
    sample = np.concatenate(ids)[: chunk.samples]

    designed = drive.designed_bore_clearance
    if solver is None:  # every sample through the exact solver (``montecarlo run --solver exact``)
        # A sample the exact solver cannot solve has NaN figures: it fails every limit.
        result = solve_or_nan(drive, profile, clearance if bores else None, METRICS)
        result["exact"] = np.ones(chunk.samples, bool)
    else:
        result = _solve_in_batches(solver, profile, clearance + designed if bores else None)
    frame = pd.DataFrame(
        {
            "sample": sample,
            "profile_grade": chunk.profile_grade,
            "bore_grade": chunk.bore_grade,
            "profile_error_mm": list(profile),
            "bore_error_mm": list(clearance),
            **{name: result[name] for name in METRICS},
            "exact": result["exact"],
        }
    )
    frame["passed"] = passes(study, frame)
    return frame, {"fallback": int(np.count_nonzero(result["exact"]))}


def _solve_in_batches(solver: PerturbationSolver, profile: np.ndarray, clearance: np.ndarray | None) -> dict:
    """The fast solver over ``SOLVE_BATCH`` samples at a time, so that a chunk's memory stays
    bounded whatever its size. Samples are solved independently: batching changes nothing."""
    parts = [
        solver.solve(profile[i : i + SOLVE_BATCH], None if clearance is None else clearance[i : i + SOLVE_BATCH])
        for i in range(0, len(profile), SOLVE_BATCH)
    ]
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}


def passes(study: Study, frame: pd.DataFrame) -> np.ndarray:
    """Whether each sample meets the study's limits."""
    ok = frame["fluctuation_percent"].to_numpy() <= study.limits.fluctuation_percent
    if study.limits.lost_motion_arcmin is not None:
        ok &= frame["lost_motion_arcmin"].to_numpy() <= study.limits.lost_motion_arcmin
    return ok


def summarise(study: Study, samples: pd.DataFrame) -> list[dict]:
    """Per grade combination: yield with its Wilson interval, quantiles, worst sample, cost."""
    alpha = 1.0 - study.limits.confidence
    cells = []
    for (pg, bg), group in samples.groupby(["profile_grade", "bore_grade"], sort=True):
        n = len(group)
        passed = int(group["passed"].sum())
        low, high = proportion_confint(passed, n, alpha=alpha, method="wilson")
        cell = {
            "profile_grade": int(pg),
            "bore_grade": int(bg),
            "samples": n,
            "passed": passed,
            "yield": passed / n,
            "yield_ci_low": float(low),
            "yield_ci_high": float(high),
            "cost": study.cost(int(pg), int(bg)),
            "exact_share": float(group["exact"].mean()),
        }
        if "audited" in group:  # the run-time audit (montecarlo.audit)
            cell.update(audited=int(group["audited"].sum()), corrected=int(group["corrected"].sum()))
        if study.sampling == "sobol":  # the replicates' interval replaces Wilson's, which is kept
            cell.update(yield_wilson_low=cell["yield_ci_low"], yield_wilson_high=cell["yield_ci_high"])
            cell.update(_replicate_interval(group, alpha))
        for name in ("fluctuation_percent", "lost_motion_arcmin", "te_pp_arcsec"):
            values = group[name].to_numpy()
            if np.all(np.isnan(values)):
                cell.update({f"{name}_p50": None, f"{name}_p95": None, f"{name}_max": None})
                continue
            cell[f"{name}_p50"] = float(np.nanquantile(values, 0.5))
            cell[f"{name}_p95"] = float(np.nanquantile(values, 0.95))
            cell[f"{name}_max"] = float(np.nanmax(values))
        worst = group["fluctuation_percent"].to_numpy()
        cell["worst_sample"] = int(group["sample"].to_numpy()[np.argmax(np.nan_to_num(worst, posinf=np.inf))])
        cells.append(cell)
    return cells


def _replicate_interval(group: pd.DataFrame, alpha: float) -> dict:
    """Randomised QMC: each block of :data:`BLOCK` samples is an independent scrambled
    Sobol' replicate; the yield's error estimate is the spread of the block yields, and
    its interval a Student t interval over the replicates (it replaces Wilson's, which
    assumes independent samples)."""
    from scipy.stats import t

    blocks = group["sample"].to_numpy() // BLOCK
    passed = group["passed"].to_numpy()
    estimates = np.array([passed[blocks == b].mean() for b in np.unique(blocks)])
    r = estimates.size
    mean = float(passed.mean())
    se = float(estimates.std(ddof=1) / math.sqrt(r)) if r > 1 else math.inf
    half = float(t.ppf(1 - alpha / 2, r - 1)) * se if r > 1 else math.inf
    return {
        "replicates": int(r),
        "yield_qmc_se": se,
        "yield_ci_low": max(0.0, mean - half),
        "yield_ci_high": min(1.0, mean + half),
    }


def recommend(study: Study, cells: list[dict]) -> tuple[dict | None, str | None]:
    """The cheapest combination whose lower confidence bound on yield reaches the target.

    Ties in cost go to the higher lower bound, then to the coarser grades.
    """
    feasible = [c for c in cells if c["yield_ci_low"] >= study.limits.target_yield]
    if not feasible:
        best = max(cells, key=lambda c: c["yield_ci_low"])
        return None, (
            f"no combination reaches a yield of {study.limits.target_yield:.1%} at {study.limits.confidence:.0%} "
            f"confidence; the best is IT{best['profile_grade']}/IT{best['bore_grade']} with a lower bound of "
            f"{best['yield_ci_low']:.1%}"
        )
    chosen = min(feasible, key=lambda c: (c["cost"], -c["yield_ci_low"], -c["profile_grade"], -c["bore_grade"]))
    return {
        k: chosen[k] for k in ("profile_grade", "bore_grade", "cost", "yield", "yield_ci_low", "yield_ci_high")
    }, None
