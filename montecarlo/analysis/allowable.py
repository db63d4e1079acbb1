"""Allowable tolerances: the largest bore or profile zone that keeps a limit, by root finding
on the exact solver's worst case (every feature at its limit) or on the Monte Carlo yield
under per-tooth errors, and the coarsest IT grade inside it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.optimize import brentq
from statsmodels.stats.proportion import proportion_confint

from ..errors import AnalysisError, InputError
from ..model.geometry import Drive
from ..model.kinematics import max_profile_error, solve, solve_or_nan
from ..model.tolerances import bore_zone, profile_zone
from .surfaces import fit_backlash_surface, fit_lost_motion_surface, uniform_grid

IT_GRADES = tuple(range(1, 19))


@dataclass(frozen=True)
class Allowable:
    """An allowable tolerance and the coarsest IT grade inside it."""

    feature: str  # "bore" or "profile"
    criterion: str  # what limit, in words
    estimate_mm: float | None  # from the fitted surface (None where none applies)
    allowable_mm: float  # confirmed by the exact solver (or the Monte Carlo bisection)
    grade: int | None  # coarsest IT grade whose zone is inside the allowable
    grade_zone_mm: float | None
    grade_value: float | None  # the limited figure at that grade
    coarser_value: float | None  # and one grade coarser
    method: str
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _coarsest(zone, allowable: float, measure, limit: float) -> dict:
    """The coarsest grade whose zone ``zone(G)`` meets the limit, by the exact ``measure``.

    Returns the :class:`Allowable` fields ``grade, grade_zone_mm, grade_value,
    coarser_value`` (the measure at that grade and one grade coarser).
    """
    grades = [g for g in IT_GRADES if zone(g) is not None and zone(g) <= allowable * (1 + 1e-12)]
    for grade in sorted(grades, reverse=True):
        value = measure(zone(grade))
        if value <= limit:
            coarser = zone(grade + 1) if grade + 1 in IT_GRADES else None
            return {"grade": grade, "grade_zone_mm": zone(grade), "grade_value": value,
                    "coarser_value": measure(coarser) if coarser is not None else None}  # fmt: skip
    return {"grade": None, "grade_zone_mm": None, "grade_value": None, "coarser_value": None}


def _root(function, low: float, high: float, what: str) -> float:
    """The root of an increasing ``function`` in ``[low, high]``, widening ``high`` if needed."""
    f_low = function(low)
    if f_low > 0:
        raise AnalysisError(what)
    for _ in range(60):
        if function(high) > 0:
            return brentq(function, low, high, xtol=1e-12, rtol=1e-12)
        low, high = high, 2 * high
    raise AnalysisError(f"{what}: no bound found")


def allowable_bore(
    drive: Drive,
    profile_error_mm: float,
    *,
    lost_motion_arcmin: float | None = None,
    dphi_rad: float | None = None,
    grid: pd.DataFrame | None = None,
) -> Allowable:
    """Allowable radial bore clearance for a uniform profile error and a play limit.

    The fitted surface gives the first estimate; the exact solver then finds the root of
    ``figure(d, Δd) = limit`` (uniform worst case, every bore at ``Δd``) and checks the
    coarsest IT grade that fits, and one grade coarser.
    """
    if drive.output is None:
        raise AnalysisError("the drive has no output mechanism: there are no bores to tolerance")
    if (lost_motion_arcmin is None) == (dphi_rad is None):
        raise AnalysisError("give one limit: lost motion [arcmin] or Δφ [rad]")
    if profile_error_mm < 0 or profile_error_mm >= max_profile_error(drive):
        raise AnalysisError(f"profile error {profile_error_mm:g} mm is outside [0, e/2) for this drive")
    name, limit = ("lost_motion_arcmin", lost_motion_arcmin) if dphi_rad is None else ("dphi_rad", dphi_rad)
    if grid is None:
        d = profile_error_mm
        grid = uniform_grid(
            drive, [0.5 * d, d, 1.5 * d] if d > 0 else [0.0, 0.005, 0.01], [bore_zone(drive, g) for g in range(5, 10)]
        )
    if name == "dphi_rad":
        fit = fit_backlash_surface(grid)
        slope = fit.value("a") + fit.value("b") * profile_error_mm
        estimate = limit / slope if slope > 0 else None
    else:
        fit = fit_lost_motion_surface(grid)
        slope = fit.value("a") + fit.value("b") * profile_error_mm
        estimate = (limit - fit.value("c") * profile_error_mm) / slope if slope > 0 else None

    def measure(clearance: float) -> float:
        return float(getattr(solve(drive, profile_error_mm, clearance), name)[0])

    unit = "arcmin" if name == "lost_motion_arcmin" else "rad"
    words = f"{'lost motion' if name == 'lost_motion_arcmin' else 'Δφ'} ≤ {limit:g} {unit}"
    at_zero = measure(0.0)
    if at_zero > limit:
        raise AnalysisError(
            f"a profile error of {profile_error_mm * 1000:g} µm alone gives {words.split(' ≤')[0]} "
            f"{at_zero:.4g} {unit}, above the limit {limit:g}: no bore tolerance can meet it"
        )
    start = max(estimate or 0.0, 1e-4) * 1.2
    allowable = _root(lambda c: measure(c) - limit, 0.0, start, f"{words} is not reachable")
    return Allowable(
        feature="bore",
        criterion=f"{words}, profile error {profile_error_mm * 1000:g} µm on every tooth, every bore at the limit",
        estimate_mm=estimate,
        allowable_mm=allowable,
        **_coarsest(lambda g: bore_zone_or_none(drive, g), allowable, measure, limit),
        method="fitted surface, then the exact solver's root (uniform worst case)",
        details={"fit": fit.as_dict(), "figure": name, "limit": limit, "at_zero_clearance": at_zero},
    )


def bore_zone_or_none(drive: Drive, grade: int) -> float | None:
    try:
        return bore_zone(drive, grade)
    except InputError:
        return None


def profile_zone_or_none(drive: Drive, grade: int) -> float | None:
    try:
        zone = profile_zone(drive, grade)
    except InputError:
        return None
    return zone if zone < max_profile_error(drive) else None


def allowable_profile(drive: Drive, fluctuation_percent: float) -> Allowable:
    """Allowable uniform profile error for a fluctuation limit (the paper's worst case)."""
    if fluctuation_percent <= 0:
        raise AnalysisError("the fluctuation limit must be positive")

    def measure(delta: float) -> float:
        return float(solve(drive, delta).fluctuation_percent[0])

    top = max_profile_error(drive) * (1 - 1e-9)
    if measure(top) <= fluctuation_percent:
        allowable = top
    else:
        allowable = brentq(lambda d: measure(d) - fluctuation_percent, 0.0, top, xtol=1e-12, rtol=1e-12)
    return Allowable(
        feature="profile",
        criterion=f"fluctuation ≤ {fluctuation_percent:g} %, the same error on every tooth",
        estimate_mm=None,
        allowable_mm=allowable,
        **_coarsest(lambda g: profile_zone_or_none(drive, g), allowable, measure, fluctuation_percent),
        method="the exact solver's root (uniform worst case)",
    )


def allowable_for_yield(
    study,
    feature: str,
    *,
    profile_grade: int | None = None,
    bore_grade: int | None = None,
    samples: int = 400,
    progress=None,
) -> Allowable:
    """Allowable zone for the study's target yield under per-tooth (and per-bore) errors.

    The zone of ``feature`` ("profile" or "bore") is scaled with the other held at its
    grade; every width sees the same random numbers (common random numbers, the study's
    distributions and seed), so the yield falls monotonically as the zone widens. The
    widest zone whose Wilson lower bound reaches the target is found by bisection on the
    fast solver; the coarsest IT grade inside it is then checked, and one grade coarser.
    """
    from ..fast.solver import FastSolver
    from ..mc.audit import relative_difference
    from ..mc.chunks import error_columns
    from ..mc.placing import draw_places, placement_of
    from ..mc.sampling import block_generator, draw_block, draw_pins, pin_generator, place_generator
    from ..mc.yields import passes

    drive = study.drive
    limits = study.limits
    if feature == "bore" and (drive.output is None or limits.lost_motion_arcmin is None):
        raise AnalysisError("a bore tolerance for a yield needs bores and a lost-motion limit in the study")
    fixed = profile_grade if feature == "bore" else bore_grade
    if fixed is None:
        fixed = (study.profile_grades if feature == "bore" else study.bore_grades)[0]
    bores = drive.output.output_pins if drive.output is not None else 0
    generator = block_generator(study.seed, 1, 1, 10**8)
    unit = draw_block(
        generator,
        samples,
        drive.z1,
        bores,
        1.0,
        1.0,
        study.profile_distribution,
        study.bore_distribution,
        study.tooth_to_tooth,
        0.0,
    )
    # Toleranced pins at their classes, drawn once (the same for every width); a bore
    # class other than H placed as at the first swept grade.
    wanted = error_columns(study)
    pins = draw_pins(
        pin_generator(study.seed, 1, 1, 10**8), samples, drive.ring_pins, bores,
        study.ring_pin_range if "ring_pin_error_mm" in wanted else None,
        study.output_pin_range if "output_pin_error_mm" in wanted else None, study.distribution_of("ring_pin"),
        study.distribution_of("output_pin"),
    )  # fmt: skip
    # Parts off their places, likewise drawn once (held as the zones widen).
    placement = None
    if study.places_toleranced:
        placement = placement_of(study, draw_places(place_generator(study.seed, 1, 1, 10**8), samples, study))
    limits_of_places = {"place_limit": study.place_limit, "bore_place_limit": study.bore_place_limit}
    ring_top = study.ring_pin_range[1] if pins.ring is not None else 0.0
    pin_clearance = pins.output if pins.output is not None else 0.0
    bore_grade_of = fixed if feature == "profile" else study.bore_grades[0]

    def floor_of(pz: float) -> float:  # the study's modification, less half a centred zone
        return study.profile_modification - (pz / 2 if study.profile_centred else 0.0)

    def ring_of(rows=slice(None)):
        return None if pins.ring is None else pins.ring[rows]

    def clearance_of(bz, rows=slice(None)):
        if not bores:
            return None
        clear = study.bore_offset_at(bz, bore_grade_of) + (pin_clearance if np.ndim(pin_clearance) == 0 else
                                                            pin_clearance[rows])  # fmt: skip
        return clear + bz * unit.bore[rows]

    zone_of = (
        (lambda g: bore_zone_or_none(drive, g)) if feature == "bore" else (lambda g: profile_zone_or_none(drive, g))
    )
    alpha = 1 - limits.confidence

    if feature == "bore":
        fixed_zone = profile_zone(drive, fixed)
        top = 4 * max(z for g in range(5, 12) if (z := zone_of(g)) is not None)
        solver = FastSolver(drive, study.profile_modification + fixed_zone + ring_top, **limits_of_places)
    else:
        fixed_zone = bore_zone(drive, fixed) if bores else 0.0
        # Per-tooth errors seldom allow a wider zone than a few times the uniform worst case.
        uniform = allowable_profile(drive, limits.fluctuation_percent).allowable_mm
        top = min((max_profile_error(drive) - study.profile_modification) * 0.9, 3 * uniform)
        if study.profile_centred:  # no wider than the designed modification leaves room for
            top = min(top, 2 * (study.profile_modification + min(study.ring_pin_range[0], 0.0)))
        solver = FastSolver(drive, study.profile_modification + top + ring_top, **limits_of_places)

    @functools.cache  # the grade checks and the exact check revisit widths the bisection saw
    def metrics(width: float) -> dict:
        pz, bz = (fixed_zone, width) if feature == "bore" else (width, fixed_zone)
        profile = floor_of(pz) + pz * unit.profile
        clipped = np.minimum(profile, solver.profile_limit - ring_top)
        return solver.solve(clipped, clearance_of(bz), ring_error=ring_of(), placement=placement)

    evaluated = 0
    # The rigid limits only: the allowable tolerance answers the paper's question (a loaded
    # study's loaded limits are the run's to check, under load).
    rigid = study.replace(limits=study.limits.rigid())

    def lower_bound(width: float) -> tuple[float, float]:
        nonlocal evaluated
        result = metrics(width)
        frame = pd.DataFrame({k: result[k] for k in ("fluctuation_percent", "lost_motion_arcmin")})
        passed = int(passes(rigid, frame).sum())
        low, _ = proportion_confint(passed, samples, alpha=alpha, method="wilson")
        evaluated += 1
        if progress:  # 12 widths of the bisection, then about 3 for the grades
            progress(
                f"step {evaluated} of about 15: {feature} zone {width * 1000:.3g} µm, {samples} samples: "
                f"yield {passed / samples:.1%}, lower bound {low:.1%}"
            )
        return float(low), passed / samples

    target = limits.target_yield
    lo, hi = top * 2.0**-12, top
    if lower_bound(lo)[0] < target:
        raise AnalysisError(
            f"even a {feature} zone of {lo * 1000:.3g} µm misses a yield of {target:.0%} with the "
            f"{'profile' if feature == 'bore' else 'bores'} at IT{fixed}"
        )
    if lower_bound(hi)[0] >= target:
        lo = hi
    else:
        for _ in range(10):  # in log width: 12 octaves to 1/85 of an octave, well inside a grade step
            middle = math.sqrt(lo * hi)
            if lower_bound(middle)[0] >= target:
                lo = middle
            else:
                hi = middle
    allowable = lo
    # The yield's lower bound must reach the target: "measure ≤ limit" on its negative.
    grading = _coarsest(zone_of, allowable, lambda z: -lower_bound(z)[0], -target)
    for key in ("grade_value", "coarser_value"):
        grading[key] = -grading[key] if grading[key] is not None else None
    grade_zone = grading["grade_zone_mm"]
    # Confirm the fast path at the chosen grade with the exact solver on 20 of its samples.
    confirmation = None
    if grade_zone is not None:
        rows = np.arange(min(20, samples))
        pz, bz = (fixed_zone, grade_zone) if feature == "bore" else (grade_zone, fixed_zone)
        fast = metrics(grade_zone)
        # A sample whose parts off their places do not fit has no exact figures (NaN), as a run's.
        exact = solve_or_nan(
            drive, floor_of(pz) + pz * unit.profile[rows], clearance_of(bz, rows),
            ("fluctuation_percent", "lost_motion_arcmin"), ring_of(rows),
            None if placement is None else placement[rows],
        )  # fmt: skip
        gaps = {}
        for name in ("fluctuation_percent", "lost_motion_arcmin"):
            difference = relative_difference(fast[name][rows], exact[name])
            gaps[name] = float(np.nanmax(difference, initial=0.0))
        confirmation = {"samples": int(rows.size), "largest_relative_difference": gaps}
    return Allowable(
        feature=feature,
        criterion=(
            f"yield ≥ {target:.0%} at {limits.confidence:.0%} confidence (Wilson lower bound) against the study's "
            f"limits, {'profile' if feature == 'bore' else 'bores'} at IT{fixed}"
        ),
        estimate_mm=None,
        allowable_mm=allowable,
        **grading,
        method=f"bisection on the fast solver with {samples} common random samples, exact solver check",
        details={"samples": samples, "exact_check": confirmation, "target_yield": study.limits.target_yield},
    )
