"""A validated study: the drive, the grades swept, the error distributions, the limits and the
costs (read from a file by :mod:`montecarlo.io.study`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import StudyError
from ..model.fits import limit_deviations
from ..model.geometry import Drive
from ..model.loaded import Load
from ..model.tolerances import bore_zone, grade_name, profile_zone, standard_tolerance
from .sampling import BLOCK, Distribution

MAX_SAMPLES = 10_000_000
UNIFORM = Distribution()


MAX_COST = 1e9  # a relative cost; sums and quotes of such numbers stay finite


def default_cost(grade: int | str) -> float:
    """Relative cost of an IT grade: ``2^((9 − G)/2)``, IT9 = 1.

    A rule of thumb for machining: each grade finer costs about √2 times more (IT7 twice
    IT9, IT5 four times). Override it per study in ``[cost]`` with quoted prices.
    """
    number = grade_name(grade)[2:]
    value = {"01": -1.0, "0": 0.0}.get(number)
    return 2.0 ** ((9.0 - (float(number) if value is None else value)) / 2.0)


SWEPT = {
    "ring_pin": ("ring-pin diameter", "rp"),
    "output_pin": ("output-pin diameter", "op"),
    "pin_position": ("ring-pin position", "pp"),
    "eccentricity": ("eccentricity", "ec"),
    "bore_position": ("bore position", "bp"),
    "pin_circle": ("pin-circle diameter", "pc"),
    "output_pin_position": ("output-pin position", "opp"),
    "bolt_circle": ("bolt-circle diameter", "bc"),
}
"""Features a study may sweep beside the profile and the bores (``<feature>_grades``,
docs/model.md §6.8): what each is called, and its tag in a run folder's name. Each also
takes a distribution of its own (``<feature>_distribution``, :meth:`Study.distribution_of`)."""
PINS = ("ring_pin", "output_pin")
"""Swept features that are pins' diameters (their distribution's default is ``pin_distribution``)."""
FITTED = (*PINS, "pin_circle", "bolt_circle")
"""Swept features whose grade is an ISO 286 class's (``<feature>_fit = "h{grade}"``)."""
PLACED = {"pin_position": "pin_position", "eccentricity": "eccentricity_tolerance",
          "bore_position": "bore_position", "output_pin_position": "output_pin_position"}  # fmt: skip
"""Swept features whose grade sets a zone's size, and the Study field that holds it."""

SWEEP_PREFIX = "sweep."
"""How a sweep's combination records its grades among a study's overrides (:meth:`Study.at`)."""


def split_overrides(overrides: Sequence[str]) -> tuple[list[str], list[str]]:
    """A study's overrides as the what-if values given with ``--set`` and the grades of a
    sweep's combination (``<feature>_grade=G``)."""
    given = [o for o in overrides if not o.startswith(SWEEP_PREFIX)]
    swept = [o.removeprefix(SWEEP_PREFIX) for o in overrides if o.startswith(SWEEP_PREFIX)]
    return given, swept


MINIMUM_LIMITS = frozenset({"torsional_stiffness_nm_per_arcmin"})
"""Figures whose limit is a least value (a drive passes at or above it); every other limit is
a largest value."""


@dataclass(frozen=True)
class Limits:
    """Acceptance limits and the yield target.

    The loaded limits (docs/model.md §8.4) hold only in a study with a ``[load]``:
    ``loaded_lost_motion_arcmin`` and ``loaded_te_pp_arcsec`` as largest values,
    ``torsional_stiffness_nm_per_arcmin`` as the least stiffness.
    """

    fluctuation_percent: float
    lost_motion_arcmin: float | None
    target_yield: float
    confidence: float
    loaded_lost_motion_arcmin: float | None = None
    torsional_stiffness_nm_per_arcmin: float | None = None
    loaded_te_pp_arcsec: float | None = None

    def rigid(self) -> Limits:
        """These limits without the loaded ones."""
        from dataclasses import replace

        return replace(self, loaded_lost_motion_arcmin=None, torsional_stiffness_nm_per_arcmin=None,
                       loaded_te_pp_arcsec=None)  # fmt: skip

    def bounds(self) -> dict[str, float]:
        """Every limit set, by figure (:data:`MINIMUM_LIMITS` are least values)."""
        names = ("fluctuation_percent", "lost_motion_arcmin", "loaded_lost_motion_arcmin",
                 "torsional_stiffness_nm_per_arcmin", "loaded_te_pp_arcsec")  # fmt: skip
        return {name: getattr(self, name) for name in names if getattr(self, name) is not None}


@dataclass(frozen=True)
class Study:
    """A validated study."""

    path: Path
    text: str
    name: str
    title: str
    seed: int
    samples: int
    drive: Drive
    profile_modification: float
    profile_grades: tuple[int, ...]
    bore_grades: tuple[int, ...]
    profile_distribution: Distribution
    bore_distribution: Distribution
    tooth_to_tooth: float
    limits: Limits
    profile_cost: dict[int, float]
    bore_cost: dict[int, float]
    sampling: str = "random"  # "random" (pseudo-random) or "sobol" (randomised quasi-Monte Carlo)
    overrides: tuple[str, ...] = ()  # what-if values over the file's ("section.key=value", montecarlo run --set)
    until_decided: bool = False  # adaptive: undecided combinations get more samples, up to max_samples
    max_samples: int | None = None  # the cap per combination (default ADAPTIVE_CAP × samples)
    load: Load | None = None  # the loaded drive's torques and contacts (docs/model.md §8), or rigid only
    bore_fit: str = "H"  # the bores' fundamental-deviation letter (ISO 286), their grade swept: "H" = [0, IT]
    output_pin_fit: str | None = None  # the output pins' tolerance class ("g6"), or pins at nominal
    ring_pin_fit: str | None = None  # the ring pins' tolerance class ("h5"), or pins at nominal
    pin_distribution: Distribution = UNIFORM  # of the pins' diameters over their zones
    profile_centred: bool = False  # the profile zone centred on the designed profile (material added or removed)
    # Parts off their places (docs/model.md §2.4, §6.7); 0 or None: in place.
    pin_position: float = 0.0  # diameter of each ring pin's position zone about its true place [mm] (ISO 1101)
    pin_circle_fit: str | None = None  # ISO 286 class of the pin circle's diameter (one per housing)
    eccentricity_tolerance: float = 0.0  # the eccentricity within e ± this [mm]
    bore_position: float = 0.0  # diameter of each bore's position zone on the disc [mm]
    output_pin_position: float = 0.0  # diameter of each output pin's position zone on the flange [mm]
    bolt_circle_fit: str | None = None  # ISO 286 class of the output pins' bolt-circle diameter (one per flange)
    place_distribution: Distribution = UNIFORM  # of the places over their zones
    # A feature's own distribution (SWEPT's names), over pin_distribution or place_distribution.
    distributions: dict[str, Distribution] = field(default_factory=dict)
    # Features swept beside the profile and the bores (docs/model.md §6.8): (feature, grades)
    # in SWEPT's order, and each one's cost per grade; a swept pin's fit holds "{grade}".
    sweep: tuple[tuple[str, tuple[int, ...]], ...] = ()
    sweep_cost: dict[str, dict[int, float]] = field(default_factory=dict)

    @property
    def digest(self) -> str:
        """SHA-256 of the study file's text and any what-if values over it: the study's
        identity in provenance."""
        text = self.text if not self.overrides else self.text + "\0" + "\0".join(self.overrides)
        return hashlib.sha256(text.encode("utf-8")).hexdigest()

    def zones(self, profile_grade: int, bore_grade: int) -> tuple[float, float]:
        """``(δ_max, Δd_max)`` of a grade combination [mm]: the zones' widths (the bores'
        from :meth:`bore_offset`)."""
        bore = bore_zone(self.drive, bore_grade) if self.drive.output is not None else 0.0
        return profile_zone(self.drive, profile_grade), bore

    def profile_floor(self, profile_grade: int) -> float:
        """The least profile offset of a grade [mm]: the designed modification, less half
        the zone where it is centred on the designed profile (material added or removed)."""
        return self.profile_modification - (profile_zone(self.drive, profile_grade) / 2 if self.profile_centred else 0)

    def bore_offset(self, bore_grade: int) -> float:
        """The bores' smallest radial clearance error at a grade: half the fit's lower
        deviation (0 for ``H``) [mm]."""
        if self.drive.output is None:
            return 0.0
        return self.bore_offset_at(bore_zone(self.drive, bore_grade), bore_grade)

    def bore_offset_at(self, width: float, bore_grade: int) -> float:
        """:meth:`bore_offset` for a bore zone ``width`` [mm] between grades (the allowable
        tolerance's bisection): ``D``–``H`` place the zone by their lower deviation, the
        same at every grade; ``JS`` centre it; ``K``–``P`` hang it below their upper
        deviation, here that of ``bore_grade``."""
        if self.drive.output is None or self.bore_fit == "H":
            return 0.0
        if self.bore_fit == "JS":
            return -width / 2
        low, high = limit_deviations(f"{self.bore_fit}{bore_grade}", self.drive.output.bore_diameter)
        return low / 2 if self.bore_fit in "DEFG" else high / 2 - width

    @property
    def ring_pin_range(self) -> tuple[float, float]:
        """How much a ring pin's radius can fall short of nominal, ``(least, most)`` [mm]:
        minus half its class's upper and lower deviations (``h5``: ``(0, IT5/2)``)."""
        if self.ring_pin_fit is None:
            return 0.0, 0.0
        low, high = limit_deviations(self.ring_pin_fit, 2 * self.drive.pin_radius)
        return -high / 2 + 0.0, -low / 2 + 0.0

    @property
    def output_pin_range(self) -> tuple[float, float]:
        """How much an output pin's radius can fall short of nominal, ``(least, most)``
        [mm]: what it adds to its bore's radial clearance."""
        if self.output_pin_fit is None or self.drive.output is None:
            return 0.0, 0.0
        low, high = limit_deviations(self.output_pin_fit, self.drive.output.output_pin_diameter)
        return -high / 2 + 0.0, -low / 2 + 0.0

    @property
    def pins_toleranced(self) -> bool:
        """Whether samples draw ring-pin or output-pin diameters (:mod:`montecarlo.mc.sampling`)."""
        return self.ring_pin_fit is not None or (self.output_pin_fit is not None and self.drive.output is not None)

    @property
    def pin_circle_range(self) -> tuple[float, float]:
        """How far the pin circle's radius can sit from nominal, ``(least, most)`` [mm]: half
        its class's deviations on the diameter."""
        return _half_deviations(self.pin_circle_fit, 2 * self.drive.pin_circle_radius)

    @property
    def bolt_circle_range(self) -> tuple[float, float]:
        """How far the output pins' bolt-circle radius can sit from nominal [mm]."""
        if self.drive.output is None:
            return 0.0, 0.0
        return _half_deviations(self.bolt_circle_fit, self.drive.output.bolt_circle_diameter)

    @property
    def ring_places(self) -> bool:
        """Whether samples draw the ring pins' places or the eccentricity."""
        return bool(self.pin_position or self.pin_circle_fit or self.eccentricity_tolerance)

    @property
    def bore_places(self) -> bool:
        """Whether samples draw the bores' or the output pins' places."""
        return self.drive.output is not None and bool(self.bore_position or self.output_pin_position or
                                                      self.bolt_circle_fit)  # fmt: skip

    @property
    def places_toleranced(self) -> bool:
        """Whether samples draw any part's place (:mod:`montecarlo.mc.placing`)."""
        return self.ring_places or self.bore_places

    @property
    def place_limit(self) -> float:
        """The farthest a ring pin can sit off its place relative to the disc's centre [mm]
        (for the fast solver's tables)."""
        return self.pin_position / 2 + max(map(abs, self.pin_circle_range)) + self.eccentricity_tolerance

    @property
    def bore_place_limit(self) -> float:
        """The farthest a bore, its output pin and the eccentric can sit off their places in all [mm]."""
        if self.drive.output is None:
            return 0.0
        return ((self.bore_position + self.output_pin_position) / 2 + max(map(abs, self.bolt_circle_range))
                + self.eccentricity_tolerance)  # fmt: skip

    @property
    def profile_limit(self) -> float:
        """Largest offset any ring pin can meet on a lobe, its profile error and its own
        shortfall [mm] (for the fast solvers' tables)."""
        largest = max(self.profile_floor(g) + profile_zone(self.drive, g) for g in self.profile_grades)
        return largest + max(self.ring_pin_range[1], 0.0)

    @property
    def clearance_limit(self) -> float:
        """Largest radial clearance error any bore can have, with its pin's [mm]."""
        if self.drive.output is None:
            return 0.0
        top = max(self.bore_offset(g) + bore_zone(self.drive, g) for g in self.bore_grades)
        return max(top + self.output_pin_range[1], 0.0)

    def cost(self, profile_grade: int, bore_grade: int) -> float:
        return self.profile_cost[profile_grade] + self.bore_cost[bore_grade]

    def at(self, grades: dict[str, int]) -> Study:
        """The study with each swept feature at ``grades`` (all of :attr:`sweep`): a study of
        its own, named ``<name>-<tag><grade>..``, whose identity records the grades. A swept
        position or eccentricity takes the ISO 286-1 standard tolerance of its size: the pin
        circle's diameter, the bolt circle's, the eccentricity ``e ± IT/2``."""
        if set(grades) != {name for name, _ in self.sweep}:
            raise ValueError(f"give a grade for every swept feature: {[name for name, _ in self.sweep]}")
        drive = self.drive
        changes: dict = {}
        for name, grade in grades.items():
            if name in FITTED:
                fit = getattr(self, f"{name}_fit")
                changes[f"{name}_fit"] = fit.replace("{grade}", str(grade))
            elif name == "pin_position":
                changes["pin_position"] = standard_tolerance(grade, 2 * drive.pin_circle_radius)
            elif name == "eccentricity":
                changes["eccentricity_tolerance"] = standard_tolerance(grade, drive.eccentricity) / 2
            else:  # a bore's or an output pin's position, on the bolt circle
                changes[PLACED[name]] = standard_tolerance(grade, drive.output.bolt_circle_diameter)
        label = ", ".join(f"{SWEPT[name][0]} IT{grade}" for name, grade in grades.items())
        return self.replace(
            name=self.name + "".join(f"-{SWEPT[name][1]}{grade}" for name, grade in grades.items()),
            title=f"{self.title} ({label})",
            overrides=(*self.overrides, *(f"{SWEEP_PREFIX}{name}_grade={grade}" for name, grade in grades.items())),
            sweep=(),
            **changes,
        )

    @property
    def features(self) -> tuple[str, ...]:
        """The :data:`SWEPT` features this study tolerances or sweeps, in that order."""
        swept = {name for name, _ in self.sweep}
        output = self.drive.output is not None
        given = {
            "ring_pin": self.ring_pin_fit is not None, "output_pin": output and self.output_pin_fit is not None,
            "pin_position": self.pin_position > 0, "pin_circle": self.pin_circle_fit is not None,
            "eccentricity": self.eccentricity_tolerance > 0, "bore_position": output and self.bore_position > 0,
            "output_pin_position": output and self.output_pin_position > 0,
            "bolt_circle": output and self.bolt_circle_fit is not None,
        }  # fmt: skip
        return tuple(name for name in SWEPT if given[name] or name in swept)

    def distribution_of(self, feature: str) -> Distribution:
        """How ``feature``'s errors spread over its zone (a :data:`SWEPT` name): its own
        distribution, or the pins' (ring and output pins) or the places' (the rest)."""
        if feature not in SWEPT:
            raise KeyError(feature)
        default = self.pin_distribution if feature in PINS else self.place_distribution
        return self.distributions.get(feature, default)

    def sweep_cost_of(self, grades: dict[str, int]) -> float:
        """The relative cost of the swept features at ``grades``."""
        return sum(self.sweep_cost[name][grade] for name, grade in grades.items())

    def replace(self, **changes) -> Study:
        from dataclasses import replace

        return replace(self, **changes)

    def with_samples(self, samples: int, option: str = "--samples") -> Study:
        """This study with ``samples`` per combination, checked as the file's value is."""
        problem = samples_problem(self.sampling, samples, self.until_decided)
        if problem:
            raise StudyError(f"{option}: {problem} ({self.path} samples with {self.sampling!r})")
        if self.max_samples is not None and samples > self.max_samples:
            raise StudyError(
                f"{option}: {samples:,} is above the study's max_samples, {self.max_samples:,} ({self.path})"
            )
        return self.replace(samples=samples)

    @property
    def sample_cap(self) -> int:
        """The most samples a combination gets (its samples, unless the run is adaptive)."""
        if not self.until_decided:
            return self.samples
        return self.max_samples if self.max_samples is not None else min(MAX_SAMPLES, ADAPTIVE_CAP * self.samples)

    def adaptive(self, max_samples: int | None = None, option: str = "--until-decided") -> Study:
        """This study run until decided (up to ``max_samples`` per combination)."""
        problem = samples_problem(self.sampling, self.samples, True)
        if problem:
            raise StudyError(f"{option}: {problem} ({self.path})")
        cap = max_samples if max_samples is not None else self.max_samples
        if cap is not None and not (self.samples <= cap <= MAX_SAMPLES and cap % BLOCK == 0):
            source = "--max-samples" if max_samples is not None else f"{self.path}: study.max_samples"
            raise StudyError(
                f"{source}: must be a multiple of {BLOCK} between the study's {self.samples:,} samples and "
                f"{MAX_SAMPLES:,}, got {cap:,}"
            )
        return self.replace(until_decided=True, max_samples=cap)


ADAPTIVE_CAP = 8  # an adaptive run's default cap: this many times the study's samples


def _half_deviations(fit: str | None, diameter: float) -> tuple[float, float]:
    """Half an ISO 286 class's lower and upper deviations on ``diameter`` [mm], (0, 0) for none."""
    if fit is None:
        return 0.0, 0.0
    low, high = limit_deviations(fit, diameter)
    return low / 2 + 0.0, high / 2 + 0.0


def samples_problem(sampling: str, samples: int, until_decided: bool = False) -> str | None:
    """Why ``samples`` per combination cannot be run with ``sampling``, or None."""
    if not 1 <= samples <= MAX_SAMPLES:
        return f"must be between 1 and {MAX_SAMPLES:,}, got {samples}"
    if sampling == "sobol" and samples < 2 * BLOCK:
        return (
            f"sampling = 'sobol' needs at least {2 * BLOCK:,} samples (two scrambled blocks of {BLOCK}, "
            f"whose spread is the error estimate), got {samples:,}"
        )
    if until_decided and samples % BLOCK:
        return (
            f"until_decided adds whole blocks of {BLOCK} samples to a combination, so samples must be a multiple of "
            f"{BLOCK}, got {samples:,}"
        )
    return None
