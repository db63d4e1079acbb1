"""Random manufacturing errors inside ISO 286 tolerance zones (docs/model.md §6).

Every tooth of a disc gets a profile error ``δ_j`` in ``[0, δ_max]`` and every bore a
radial clearance error ``Δd_j`` in ``[0, Δd_max]``, on top of any designed equidistant
modification and designed clearance. The profile zone can be split into a part common
to all teeth of a disc (wire offset, wear, temperature in wire EDM) and an independent
tooth-to-tooth part: ``δ_j = (1 − t)·δ_max·c + t·δ_max·w_j`` with ``t`` the
``tooth_to_tooth`` share and ``c, w_j`` drawn in ``[0, 1]``. ``t = 1`` (the default) is
all independent, ``t = 0`` all common (the paper's uniform case at a random level).

Reproducibility: every draw comes from a :class:`numpy.random.Generator` seeded by
``SeedSequence(seed, spawn_key=(profile grade, bore grade, block))`` (the children
``SeedSequence.spawn`` makes, addressed directly), one per fixed block of
:data:`BLOCK` samples. Chunks of work are whole blocks, so the same study and seed give
the same samples whatever the chunk size, the order or the number of workers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import qmc, truncnorm

from ..model.tolerances import GRADES, grade_name

BLOCK = 500
"""Samples per random-number block; a chunk of work is a whole number of blocks."""

KINDS = ("uniform", "normal", "worst", "empirical")
SAMPLING_METHODS = ("random", "sobol")


CP_RANGE = (0.1, 10.0)
"""The process capabilities a normal distribution takes: σ between a sixtieth of the zone and
1.7 times it (beyond, a normal is a point or a uniform in all but name)."""


@dataclass(frozen=True)
class Distribution:
    """How a feature's error is spread over its zone, as a fraction ``f`` in ``[0, 1]``.

    Parameters
    ----------
    kind : {"uniform", "normal", "worst", "empirical"}
        ``uniform``: ``f ~ U(0, 1)``. ``normal``: a normal distribution truncated to the
        zone, ``σ = 1/(6 cp)`` and centred, or off-centre towards the upper limit (more
        material removed, more clearance: the cautious side) so that
        ``min(1 − μ, μ)/(3σ) = cpk``. ``worst``: every feature at the zone limit, the
        seed paper's case. ``empirical``: resampled from measured fractions.
    cp, cpk : float
        Process capability and its off-centre form (``cpk <= cp``), for ``normal``.
    fractions : tuple of float
        Measured deviations as fractions of their zone, for ``empirical``.
    """

    kind: str = "uniform"
    cp: float = 1.0
    cpk: float | None = None
    fractions: tuple[float, ...] = field(default=(), repr=False)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"distribution must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.kind == "normal":
            if not (math.isfinite(self.cp) and self.cp > 0):
                raise ValueError(f"cp must be a positive number, got {self.cp!r}")
            if not CP_RANGE[0] <= self.cp <= CP_RANGE[1]:  # beyond: σ of the zone's width in 60 or 1/60
                raise ValueError(f"cp must lie between {CP_RANGE[0]:g} and {CP_RANGE[1]:g}, got {self.cp:g}")
            if self.cpk is not None and not (math.isfinite(self.cpk) and 0 < self.cpk <= self.cp):
                raise ValueError(f"cpk must be positive and at most cp = {self.cp:g}, got {self.cpk!r}")
        if self.kind == "empirical":
            if len(self.fractions) < 2:
                raise ValueError("an empirical distribution needs at least two measured fractions")
            if not all(0.0 <= f <= 1.0 for f in self.fractions):
                raise ValueError("measured fractions must lie in [0, 1] (deviation / zone width)")

    @property
    def mean_and_sigma(self) -> tuple[float, float]:
        """Mean and standard deviation of the untruncated normal, in zone fractions."""
        sigma = 1.0 / (6.0 * self.cp)
        mean = 0.5 if self.cpk is None else 1.0 - 3.0 * sigma * self.cpk
        return mean, sigma

    def quantile(self, u: np.ndarray) -> np.ndarray:
        """Zone fraction for uniform variates ``u`` in ``[0, 1)`` (inverse CDF)."""
        if self.kind == "uniform":
            return u
        if self.kind == "worst":
            return np.ones_like(u)
        if self.kind == "normal":
            mean, sigma = self.mean_and_sigma
            return truncnorm.ppf(u, (0.0 - mean) / sigma, (1.0 - mean) / sigma, loc=mean, scale=sigma)
        values = np.sort(np.asarray(self.fractions, dtype=float))
        return values[np.minimum((u * values.size).astype(np.int64), values.size - 1)]


def _stream(seed: int, profile_grade: int | str, bore_grade: int | str, *key: int) -> np.random.Generator:
    grades = (GRADES.index(grade_name(profile_grade)[2:]), GRADES.index(grade_name(bore_grade)[2:]))
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(*grades, *key)))


def block_generator(seed: int, profile_grade: int | str, bore_grade: int | str, block: int) -> np.random.Generator:
    """The generator of one block of one grade combination (the only source of randomness)."""
    return _stream(seed, profile_grade, bore_grade, int(block))


def pin_generator(seed: int, profile_grade: int | str, bore_grade: int | str, block: int) -> np.random.Generator:
    """The generator of one block's pin diameters (ring pins, output pins): a stream of its
    own beside the block's profile and bore errors, so that a study without toleranced
    pins draws what it always drew."""
    return _stream(seed, profile_grade, bore_grade, int(block), 1)


def place_generator(seed: int, profile_grade: int | str, bore_grade: int | str, block: int) -> np.random.Generator:
    """The generator of one block's parts off their places (:mod:`montecarlo.mc.placing`): a
    stream of its own, so that a study without toleranced places draws what it always drew."""
    return _stream(seed, profile_grade, bore_grade, int(block), 2)


@dataclass(frozen=True)
class Pins:
    """Sampled pins of one block: how much each ring pin's radius ``(S, N)`` and each output
    pin's ``(S, N_cs)`` falls short of nominal [mm] (None where the study does not tolerance them)."""

    ring: np.ndarray | None
    output: np.ndarray | None


def draw_pins(
    generator: np.random.Generator,
    samples: int,
    ring_pins: int,
    output_pins: int,
    ring_range: tuple[float, float] | None,
    output_range: tuple[float, float] | None,
    distribution: Distribution,
    output_distribution: Distribution | None = None,
) -> Pins:
    """One block's pin diameters: every pin's radius shortfall drawn in its range
    ``(least, most)`` [mm] (None: not toleranced), as a fraction of the range from
    ``distribution`` (upper end: the thinner pin, the cautious side); the output pins' from
    ``output_distribution`` where given."""
    ring_count = ring_pins if ring_range is not None else 0
    out_count = output_pins if output_range is not None else 0
    u = generator.random((samples, ring_count + out_count))
    ring = output = None
    if ring_range is not None:
        low, high = ring_range
        ring = low + (high - low) * distribution.quantile(u[:, :ring_count])
    if output_range is not None:
        low, high = output_range
        spread = distribution if output_distribution is None else output_distribution
        output = low + (high - low) * spread.quantile(u[:, ring_count:])
    return Pins(ring, output)


def audit_generator(seed: int) -> np.random.Generator:
    """The generator of the run-time audit's random samples (:mod:`montecarlo.mc.audit`): a
    stream of the study's seed apart from every block's."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(len(GRADES), len(GRADES), 0)))


@dataclass(frozen=True)
class Errors:
    """Sampled errors of one block: ``profile`` ``(S, z1)`` and ``bore`` ``(S, N_cs)`` [mm]."""

    profile: np.ndarray
    bore: np.ndarray


def draw_block(
    generator: np.random.Generator,
    samples: int,
    z1: int,
    bores: int,
    profile_zone: float,
    bore_zone: float,
    profile: Distribution,
    bore: Distribution,
    tooth_to_tooth: float = 1.0,
    profile_offset: float = 0.0,
    method: str = "random",
) -> Errors:
    """Draw one block of errors.

    Parameters
    ----------
    generator : numpy.random.Generator
        From :func:`block_generator`.
    samples, z1, bores : int
        Samples in the block, lobes, bores.
    profile_zone, bore_zone : float
        ``δ_max`` and ``Δd_max`` [mm].
    profile, bore : Distribution
    tooth_to_tooth : float
        Independent share of the profile zone, ``0 <= t <= 1``.
    profile_offset : float
        Designed equidistant modification added to every lobe [mm].
    method : {"random", "sobol"}
        ``sobol``: the block is one scrambled Sobol' sequence (scipy.stats.qmc), seeded
        from ``generator``: randomised quasi-Monte Carlo, each block an independent
        replicate, so the spread of the block estimates is the error estimate.
    """
    dimension = 1 + z1 + bores  # one fixed layout: common, teeth, bores
    if method == "sobol":
        sobol = qmc.Sobol(dimension, scramble=True, seed=generator)
        u = sobol.random_base2(max(0, math.ceil(math.log2(samples))))[:samples]
    else:
        u = generator.random((samples, dimension))
    common = (1.0 - tooth_to_tooth) * profile_zone * profile.quantile(u[:, :1])
    teeth = tooth_to_tooth * profile_zone * profile.quantile(u[:, 1 : 1 + z1])
    bore_error = bore_zone * bore.quantile(u[:, 1 + z1 :])
    return Errors(profile_offset + common + teeth, bore_error)
