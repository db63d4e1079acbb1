"""The run-time audit: the fast path against the exact solver where it can change the answer.

A yield depends only on whether each sample passes, so the audit re-solves with the exact
solver (:func:`montecarlo.model.kinematics.solve`) exactly the samples whose verdict the fast
path's error could flip, plus a fixed sample of the rest:

* **near a limit**: every sample whose fast figure lies within :data:`BAND` times the
  fast path's stated accuracy (:data:`TOLERANCE`) of a limit, the closest first, up to
  :data:`CAP` per grade combination where those samples' verdicts could decide whether
  it meets the yield target, up to :data:`CAP_CLEAR` where they cannot (they are then a
  sample of the fast path's accuracy near the limits; a flip there moves the yield by
  one sample and cannot change the answer);
* **worst**: the sample with the largest fluctuation and the one with the largest lost
  motion of each combination (they feed the report and the worst-pattern search);
* **random**: :data:`RANDOM` samples of the whole run, whatever its size, drawn from the
  study's seed (:func:`montecarlo.mc.sampling.audit_generator`).

An audited sample that disagrees beyond :data:`TOLERANCE` takes the exact figures: it is
counted and reported, never lost. Only a systematic disagreement, more than
:data:`SYSTEMATIC` of the audited samples (and at least :data:`SYSTEMATIC_MINIMUM`),
stops the run (:class:`AuditStopped`), and the finished chunks stay on disk.

Where rigid kinematics reads a tip event (fluctuation of :data:`TIP_EVENT` per cent or
more: the disc's angle jumps where a lobe's tip meets a pin, and the ratio reads 100 %
or turns back) the figure is not a measurement: 99.99 % and ∞ are the same verdict.
Two tip events agree on fluctuation; the other figures are compared as usual.

Everything selected depends only on the study, the seed and the fast figures of all
samples, so the audit, like the chunks, is the same for any number of workers.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from statsmodels.stats.proportion import proportion_confint

from ..errors import AuditStopped
from ..model.kinematics import solve_or_nan
from ..model.loaded import FIGURES as LOADED
from ..model.loaded import solve_loaded_or_nan
from ..model.places import Placement
from .sampling import audit_generator
from .study import MINIMUM_LIMITS, Study
from .yields import limits_of, passes

TOLERANCE = {  # relative: the fast path's stated accuracy
    "fluctuation_percent": 0.005, "lost_motion_arcmin": 0.001,
    "loaded_lost_motion_arcmin": 1e-4, "torsional_stiffness_nm_per_arcmin": 1e-4, "loaded_te_pp_arcsec": 1e-4,
}  # fmt: skip
BAND = 2.0  # samples within BAND × TOLERANCE of a limit can flip: audited
CAP = 64  # near-limit samples audited per grade combination whose verdict they could decide, the closest first
CAP_CLEAR = 8  # in a combination clear of the target either way
RANDOM = 64  # samples of the whole run audited at random
SYSTEMATIC = 0.05  # share of the audited samples that may disagree before the run stops
SYSTEMATIC_MINIMUM = 3  # and the fewest disagreements that can be systematic
TIP_EVENT = 50.0  # [%] rigid fluctuation from which a sample is a tip event
ABSOLUTE_FLOOR = 1e-9  # [% or arcmin] differences below this are round-off of figures near zero
COMPARED = ("fluctuation_percent", "lost_motion_arcmin", "te_pp_arcsec", "phi0_rad", "dphi_rad")
"""The rigid figures compared; a loaded study compares its loaded figures too (:func:`compared_of`)."""
KEY = ["profile_grade", "bore_grade", "sample"]


def select(study: Study, samples: pd.DataFrame) -> pd.DataFrame:
    """The samples to audit, one row each: the grades, ``sample`` and ``reason``.

    ``samples`` holds every sample's fast figures and ``passed`` (one row per sample, the
    columns of a chunk). ``reason`` names every reason a sample was chosen for, joined by
    ``+`` (``near limit``, ``worst``, ``random``); rows come in (combination, sample)
    order. Near-limit samples are audited up to :data:`CAP` in a combination where their
    verdicts could decide whether it meets the yield target (:func:`can_decide`), up to
    :data:`CAP_CLEAR` elsewhere. The frame's ``attrs["near_limit"]`` holds, per
    combination, how many samples lay near a limit, how many were audited and whether
    they could decide.
    """
    chosen: dict[tuple[int, int, int], list[str]] = {}
    near_limit = []
    limits = limits_of(study)
    for (pg, bg), group in samples.groupby(["profile_grade", "bore_grade"], sort=True):
        ids = group["sample"].to_numpy()
        distance = np.full(len(group), np.inf)
        for metric, limit in limits.items():
            values = group[metric].to_numpy(dtype=float)
            with np.errstate(invalid="ignore"):
                distance = np.fmin(distance, np.abs(values - limit) / limit / (BAND * TOLERANCE[metric]))
        near = np.flatnonzero(distance <= 1.0)
        decisive = can_decide(study, group["passed"].to_numpy(), near)
        taken = near[np.lexsort((ids[near], distance[near]))][: CAP if decisive else CAP_CLEAR]
        for i in taken:
            chosen.setdefault((int(pg), int(bg), int(ids[i])), []).append("near limit")
        near_limit.append(
            {"profile_grade": int(pg), "bore_grade": int(bg), "samples": len(group), "near_limit": int(near.size),
             "audited": int(taken.size), "can_decide": decisive}
        )  # fmt: skip
        for metric in limits:
            values = group[metric].to_numpy(dtype=float) * (-1.0 if metric in MINIMUM_LIMITS else 1.0)
            values = np.nan_to_num(values, nan=-np.inf)
            if np.isfinite(values).any() or np.isposinf(values).any():
                chosen.setdefault((int(pg), int(bg), int(ids[int(np.argmax(values))])), []).append("worst")
    ordered = samples.sort_values(KEY)[KEY].to_numpy()
    picks = audit_generator(study.seed).choice(len(ordered), size=min(RANDOM, len(ordered)), replace=False)
    for pg, bg, sample in ordered[np.sort(picks)]:
        chosen.setdefault((int(pg), int(bg), int(sample)), []).append("random")
    rows = [(*key, "+".join(dict.fromkeys(reasons))) for key, reasons in sorted(chosen.items())]
    frame = pd.DataFrame(rows, columns=[*KEY, "reason"])
    frame.attrs["near_limit"] = near_limit
    return frame


def can_decide(study: Study, passed: np.ndarray, near: np.ndarray) -> bool:
    """Whether the verdicts of the samples ``near`` a limit could decide if a combination
    meets the yield target: its interval's lower bound with all of them failing against
    the bound with all of them passing, on either side of the target.

    A scrambled Sobol' study's interval comes from its replicates, not from the counts:
    there every combination counts as one they could decide.
    """
    if study.sampling != "random":
        return True
    n = passed.size
    low_count = int(np.count_nonzero(passed)) - int(np.count_nonzero(passed[near]))
    high_count = low_count + near.size
    alpha = 1.0 - study.limits.confidence
    low = proportion_confint(low_count, n, alpha=alpha, method="wilson")[0]
    high = proportion_confint(high_count, n, alpha=alpha, method="wilson")[0]
    target = study.limits.target_yield
    return (low >= target) != (high >= target)


def compared_of(study: Study) -> tuple[str, ...]:
    """The figures the audit compares: the rigid ones, and the loaded ones of a loaded study."""
    return COMPARED + (LOADED if study.load is not None else ())


def solve_exactly(
    study: Study,
    profile: np.ndarray,
    bore: np.ndarray | None,
    ring: np.ndarray | None = None,
    placement: Placement | None = None,
) -> dict[str, np.ndarray]:
    """The exact solver's figures of samples ``(S, z1)``, bore errors ``(S, N_cs)``, ring
    pins' shortfalls ``(S, N)`` or None [mm] (:func:`montecarlo.mc.chunks.solver_errors`) and
    parts off their places (:func:`montecarlo.mc.placing.placement_of`);
    in a loaded study also the loaded reference's (:func:`montecarlo.model.loaded.solve_loaded`).

    A sample the exact solver cannot solve gets NaN figures and ``solved`` False
    (:func:`montecarlo.model.kinematics.solve_or_nan`): the audit counts it and keeps its fast
    figures; the rest of the batch is not lost. A sample the loaded reference refuses (a
    contact loaded past the line-contact formula) gets NaN loaded figures.
    """
    result = solve_or_nan(study.drive, profile, bore, COMPARED, ring, placement)
    if study.load is not None:
        loaded = solve_loaded_or_nan(study.drive, profile, bore, study.load, ring_error=ring, placement=placement)
        result.update(loaded)
    return result


def relative_difference(fast: np.ndarray, exact: np.ndarray) -> np.ndarray:
    """``|fast − exact| / |exact|``, the one measure of agreement [-].

    0 where both are equal (infinities included) or differ by less than
    :data:`ABSOLUTE_FLOOR`; ∞ where one is infinite and the other not; NaN where both are
    NaN (a figure the drive does not have).
    """
    fast, exact = np.asarray(fast, dtype=float), np.asarray(exact, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        gap = np.abs(fast - exact)
        relative = gap / np.abs(exact)
    relative = np.where(gap < ABSOLUTE_FLOOR, 0.0, relative)
    relative = np.where(fast == exact, 0.0, relative)
    relative = np.where(np.isinf(fast) != np.isinf(exact), np.inf, relative)
    return np.where(np.isnan(fast) & np.isnan(exact), np.nan, relative)


def compare(audited: pd.DataFrame) -> pd.DataFrame:
    """Each audited sample's relative differences and whether it disagrees.

    ``audited`` has the fast figures as ``<metric>`` and the exact ones as
    ``exact_<metric>``. Adds ``difference_<metric>``, ``tip_event`` (both solvers read one)
    and ``disagrees`` (a decision metric beyond :data:`TOLERANCE`).
    """
    out = audited.copy()
    tip = (out["fluctuation_percent"].to_numpy() >= TIP_EVENT) & (
        out["exact_fluctuation_percent"].to_numpy() >= TIP_EVENT
    )
    out["tip_event"] = tip
    disagrees = np.zeros(len(out), bool)
    for metric in _present(out):
        difference = relative_difference(out[metric].to_numpy(), out[f"exact_{metric}"].to_numpy())
        if metric == "fluctuation_percent":
            difference = np.where(tip, 0.0, difference)
        out[f"difference_{metric}"] = difference
        if metric in TOLERANCE:
            disagrees |= np.nan_to_num(difference, nan=0.0) > TOLERANCE[metric]
    if "exact_solved" in out:  # a sample the exact solver could not solve keeps its fast figures
        disagrees &= out["exact_solved"].to_numpy(dtype=bool)
    out["disagrees"] = disagrees
    return out


def verdict(study: Study, compared: pd.DataFrame, folder: str) -> dict:
    """The audit's record for ``provenance.json`` and the report; raises on a systematic
    disagreement.

    Raises
    ------
    AuditStopped
        More than :data:`SYSTEMATIC` of the audited samples (and at least
        :data:`SYSTEMATIC_MINIMUM`) disagree.
    """
    n = len(compared)
    near_limit = compared.attrs.get("near_limit", [])
    wrong = compared[compared["disagrees"]]
    reasons: dict[str, int] = {}
    for reason in compared["reason"]:
        for part in reason.split("+"):
            reasons[part] = reasons.get(part, 0) + 1
    largest, where = {}, {}
    metrics = _present(compared)
    for metric in metrics:
        values = compared[f"difference_{metric}"].to_numpy(dtype=float)
        if n == 0 or np.all(np.isnan(values)):
            largest[metric] = None
            continue
        i = int(np.nanargmax(values))
        largest[metric] = float(values[i])
        where[metric] = {k: int(compared[k].iloc[i]) for k in KEY}
    flipped = 0
    if n:  # over every audited sample the exact solver solved: a flip near a limit counts however small
        solved = compared[compared["exact_solved"]] if "exact_solved" in compared else compared
        exact = solved[[f"exact_{m}" for m in metrics]].set_axis(list(metrics), axis=1)
        flipped = int(np.count_nonzero(passes(study, solved) != passes(study, exact)))
    record = {
        "samples": n,
        "reasons": reasons,
        "near_limit_found": sum(c["near_limit"] for c in near_limit),
        "near_limit_unaudited": sum(c["near_limit"] - c["audited"] for c in near_limit),
        "near_limit_by_combination": near_limit,
        "band_relative": {m: BAND * TOLERANCE[m] for m in limits_of(study)},
        "cap_per_combination": CAP,
        "cap_clear_of_the_target": CAP_CLEAR,
        "random": RANDOM,
        "tolerance_relative": dict(TOLERANCE),
        "tip_events": int(compared["tip_event"].sum()) if n else 0,
        "exact_failed": int((~compared["exact_solved"]).sum()) if "exact_solved" in compared else 0,
        "disagreements": len(wrong),
        "corrected": len(wrong),
        "verdicts_changed": flipped,
        "largest_relative_difference": largest,
        "largest_at": where,
        "systematic_share": SYSTEMATIC,
    }
    if len(wrong) >= SYSTEMATIC_MINIMUM and len(wrong) > SYSTEMATIC * n:
        metric = max(TOLERANCE, key=lambda m: (largest.get(m) or 0.0) / TOLERANCE[m])  # the furthest beyond its own
        at = where.get(metric, {})
        raise AuditStopped(
            f"{study.name}: the fast path disagrees with the exact solver on {len(wrong)} of {n} audited samples "
            f"({len(wrong) / n:.1%}, more than {SYSTEMATIC:.0%}); largest {_percent(largest.get(metric))} in "
            f"{metric} (tolerance {100 * TOLERANCE[metric]:g} %) at "
            f"IT{at.get('profile_grade')}/IT{at.get('bore_grade')} sample {at.get('sample')}. "
            f"Nothing is lost: the chunks and the audit are kept in {folder}. "
            "Run it again with '--solver exact --force' to solve every sample with the exact solver (slower), "
            "and please report this study file: the fast path should not disagree"
        )
    return record


def corrections(compared: pd.DataFrame) -> pd.DataFrame:
    """The audited samples with the figures the run keeps: the exact solver's for every
    sample it solved (the reference, and the one verdict that counts near a limit, however
    small the difference), the fast path's where it could not. One row per audited sample:
    the key, ``corrected`` (it disagreed beyond :data:`TOLERANCE`), ``exact`` (it takes
    the exact figures) and every compared metric."""
    solved = (
        compared["exact_solved"].to_numpy(dtype=bool) if "exact_solved" in compared else np.ones(len(compared), bool)
    )
    out = compared[KEY].copy()
    out["corrected"] = compared["disagrees"].to_numpy()
    out["exact"] = solved
    for metric in _present(compared):
        out[metric] = np.where(solved, compared[f"exact_{metric}"], compared[metric])
    return out


def _present(frame: pd.DataFrame) -> tuple[str, ...]:
    """The compared figures a frame of audited samples holds (the rigid ones, and the loaded)."""
    return tuple(m for m in (*COMPARED, *LOADED) if f"exact_{m}" in frame)


def _percent(value: float | None) -> str:
    if value is None:
        return "–"
    return "∞" if math.isinf(value) else f"{100 * value:.3g} %"
