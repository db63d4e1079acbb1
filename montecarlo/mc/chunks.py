"""The Monte Carlo engine: chunks of samples through the fast solver, summarised.

A chunk is a whole number of random-number blocks (:data:`montecarlo.mc.sampling.BLOCK`) of
one grade combination. Its samples are solved by the tabulated fast path
(:class:`montecarlo.fast.solver.FastSolver`). Everything a chunk returns depends
only on the study, the seed and the chunk's blocks, so results do not depend on chunk
size, order or workers. The fast path is audited against the exact solver once every
chunk is done (:mod:`montecarlo.mc.audit`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..fast.loaded import LoadedSolver
from ..fast.solver import FastSolver
from ..model.kinematics import solve_or_nan
from ..model.loaded import FIGURES as LOADED
from ..model.loaded import solve_loaded_or_nan
from ..model.places import Placement
from .placing import draw_places, place_columns, placement_of
from .sampling import BLOCK, block_generator, draw_block, draw_pins, pin_generator, place_generator
from .study import Study
from .yields import passes

METRICS = ("fluctuation_percent", "te_pp_arcsec", "lost_motion_arcmin", "phi0_rad", "dphi_rad")
"""The rigid figures of every sample; a loaded study adds :data:`montecarlo.model.loaded.FIGURES`
(:func:`metrics_of`)."""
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


def extend(combination: tuple[int, int], have: int, want: int, chunk_samples: int = 5 * BLOCK) -> list[Chunk]:
    """The chunks that take one combination from ``have`` to ``want`` samples (both whole
    blocks): the next blocks of its own random stream, so an adaptive run draws the
    samples a larger fixed run would."""
    blocks_per_chunk = max(1, round(chunk_samples / BLOCK))
    start, stop = have // BLOCK, want // BLOCK
    return [
        Chunk(*combination, first, min(blocks_per_chunk, stop - first), BLOCK * min(blocks_per_chunk, stop - first))
        for first in range(start, stop, blocks_per_chunk)
    ]


def fast_solver(study: Study) -> FastSolver:
    """The study's fast solver (tables for its drive, its largest profile and bore errors and
    its parts' farthest places)."""
    return FastSolver(study.drive, study.profile_limit, bore_limit=study.clearance_limit,
                      place_limit=study.place_limit, bore_place_limit=study.bore_place_limit)  # fmt: skip


def metrics_of(study: Study) -> tuple[str, ...]:
    """The figures of each sample of a study: the rigid ones, and the loaded ones of a loaded study."""
    return METRICS + (LOADED if study.load is not None else ())


def loaded_solver(study: Study) -> LoadedSolver | None:
    """The study's loaded fast solver (tables for its drive, load, largest profile error and
    how far its ring pins sit off their places), or None for a rigid study."""
    if study.load is None:
        return None
    return LoadedSolver(study.drive, study.load, study.profile_limit, place_limit=study.place_limit)


def run_chunk(
    study: Study, solver: FastSolver | None, chunk: Chunk, loaded: LoadedSolver | None = None
) -> tuple[pd.DataFrame, dict]:
    """Sample and solve one chunk: by the fast solver, or by the exact solver (``None``);
    a loaded study's loaded figures by ``loaded``, or by the reference (``None``).

    Returns
    -------
    samples : pandas.DataFrame
        One row per sample: ``sample`` (id within its combination), the grades, the
        sampled ``profile_error_mm`` (z1 values, lobe order) and ``bore_error_mm`` (one
        per bore, bore order), with toleranced pins ``ring_pin_error_mm`` (one per ring
        pin) and ``output_pin_error_mm`` (one per output pin: how much each pin's radius
        falls short, :func:`solver_errors`), the metrics, ``exact`` (solved by the exact solver) and
        ``passed``; a loaded study's loaded figures and ``loaded_exact`` (by the reference).
    info : dict
        ``fallback``: samples the fast solver handed to the exact solver
        (``loaded_fallback``: to the loaded reference).

    The run-time audit of the fast path against the exact solver is a stage of its own,
    after every chunk (:mod:`montecarlo.mc.audit`): what it audits depends on all samples.
    """
    drive = study.drive
    profile_zone, bore_zone = study.zones(chunk.profile_grade, chunk.bore_grade)
    bores = drive.output.output_pins if drive.output is not None else 0
    profiles, bore_errors, rings, outputs, places, ids = [], [], [], [], [], []
    wanted = error_columns(study)
    ring_range = study.ring_pin_range if "ring_pin_error_mm" in wanted else None
    output_range = study.output_pin_range if "output_pin_error_mm" in wanted else None
    offset = study.bore_offset(chunk.bore_grade)
    for block in range(chunk.first, chunk.first + chunk.blocks):
        generator = block_generator(study.seed, chunk.profile_grade, chunk.bore_grade, block)
        errors = draw_block(
            generator, BLOCK, drive.z1, bores, profile_zone, bore_zone, study.profile_distribution,
            study.bore_distribution, study.tooth_to_tooth, study.profile_floor(chunk.profile_grade), study.sampling,
        )  # fmt: skip
        profiles.append(errors.profile)
        bore_errors.append(errors.bore + offset)
        if study.pins_toleranced:
            pins = draw_pins(
                pin_generator(study.seed, chunk.profile_grade, chunk.bore_grade, block), BLOCK, drive.ring_pins,
                bores, ring_range, output_range, study.distribution_of("ring_pin"), study.distribution_of("output_pin"),
            )  # fmt: skip
            rings.append(pins.ring)
            outputs.append(pins.output)
        if study.places_toleranced:
            places.append(draw_places(place_generator(study.seed, chunk.profile_grade, chunk.bore_grade, block), BLOCK,
                                      study))  # fmt: skip
        ids.append(block * BLOCK + np.arange(BLOCK))
    profile = np.concatenate(profiles)[: chunk.samples]
    bore_error = np.concatenate(bore_errors)[: chunk.samples]
    sample = np.concatenate(ids)[: chunk.samples]
    drawn = {"profile_error_mm": list(profile), "bore_error_mm": list(bore_error)}
    ring = bore = None
    if ring_range is not None:
        ring = np.concatenate(rings)[: chunk.samples]
        drawn["ring_pin_error_mm"] = list(ring)
    if bores:  # the solvers take each bore's clearance error with its pin's shortfall (solver_errors)
        bore = bore_error
        if output_range is not None:
            output = np.concatenate(outputs)[: chunk.samples]
            drawn["output_pin_error_mm"] = list(output)
            bore = bore_error + output
    placement = None
    if places:
        sampled = {name: np.concatenate([block[name] for block in places])[: chunk.samples]
                   for name in place_columns(study)}  # fmt: skip
        placement = placement_of(study, sampled)
        drawn.update({name: list(values) if values.ndim > 1 else values for name, values in sampled.items()})

    if solver is None:  # every sample through the exact solver (``montecarlo run --solver exact``)
        # A sample the exact solver cannot solve has NaN figures: it fails every limit.
        result = solve_or_nan(drive, profile, bore, METRICS, ring, placement)
        result["exact"] = np.ones(chunk.samples, bool)
    else:
        result = _solve_in_batches(solver, profile, bore, ring, placement)
    columns = {name: result[name] for name in METRICS}
    info = {"fallback": int(np.count_nonzero(result["exact"]))}
    if study.load is not None:
        if loaded is not None:
            figures = _solve_in_batches(loaded, profile, bore, ring, placement)
        else:  # every sample through the reference (``montecarlo run --solver exact``); NaN: fails every limit
            figures = {
                **solve_loaded_or_nan(drive, profile, bore, study.load, ring_error=ring, placement=placement),
                "loaded_exact": np.ones(len(profile), bool),
            }
        columns.update({name: figures[name] for name in LOADED})
        info["loaded_fallback"] = int(np.count_nonzero(figures["loaded_exact"]))
    frame = pd.DataFrame(
        {
            "sample": sample,
            "profile_grade": chunk.profile_grade,
            "bore_grade": chunk.bore_grade,
            **drawn,
            **columns,
            "exact": result["exact"],
            **({"loaded_exact": figures["loaded_exact"]} if study.load is not None else {}),
        }
    )
    frame["passed"] = passes(study, frame)
    return frame, info


def _solve_in_batches(
    solver: FastSolver | LoadedSolver,
    profile: np.ndarray,
    bore_error: np.ndarray | None,
    ring: np.ndarray | None = None,
    placement: Placement | None = None,
) -> dict:
    """A fast solver (rigid or loaded) over ``SOLVE_BATCH`` samples at a time, so that a chunk's memory stays
    bounded whatever its size. Samples are solved independently: batching changes nothing."""

    def part(array, i: int):
        return None if array is None else array[i : i + SOLVE_BATCH]

    def solve(i: int) -> dict:
        places = {} if placement is None else {"placement": part(placement, i)}
        return solver.solve(profile[i : i + SOLVE_BATCH], part(bore_error, i), ring_error=part(ring, i), **places)

    parts = [solve(i) for i in range(0, len(profile), SOLVE_BATCH)]
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}


ERRORS = ("profile_error_mm", "bore_error_mm")
"""The sampled errors every sample's row holds (lists: one value per lobe, per bore)."""
PIN_ERRORS = ("ring_pin_error_mm", "output_pin_error_mm")
"""And a study with toleranced pins (:func:`error_columns`)."""


def error_columns(study: Study) -> tuple[str, ...]:
    """The sampled-error columns of a study's samples."""
    extra = ("ring_pin_error_mm",) if study.ring_pin_fit is not None else ()
    if study.output_pin_fit is not None and study.drive.output is not None:
        extra += ("output_pin_error_mm",)
    return ERRORS + extra + place_columns(study)


def solver_errors(study: Study, frame: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """What the solvers take from samples' rows: the profile errors ``(S, z1)``, each
    bore's radial clearance error with its output pin's shortfall added ``(S, N_cs)``
    (docs/model.md §2.3; zeros without an output mechanism) and the ring pins'
    shortfalls ``(S, N)`` (None where the study does not tolerance them) [mm]."""

    def stacked(name: str, width: int) -> np.ndarray:
        return np.stack(frame[name].to_numpy()) if len(frame) else np.empty((0, width))

    profile = stacked("profile_error_mm", study.drive.z1)
    bores = study.drive.output.output_pins if study.drive.output is not None else 0
    bore = stacked("bore_error_mm", bores)
    if "output_pin_error_mm" in frame.columns:
        bore = bore + stacked("output_pin_error_mm", bores)
    ring = stacked("ring_pin_error_mm", study.drive.ring_pins) if "ring_pin_error_mm" in frame.columns else None
    return profile, bore, ring
