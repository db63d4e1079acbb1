"""The worst case inside the zones: structured error patterns and a greedy search for the
pattern that maximises fluctuation and lost motion; the ratio and TE curves of a sample.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from ..model.kinematics import solve


def ratio_curves(
    study, worst_profile_error: Sequence[float], cell: dict, ring_error=None, placement=None
) -> pd.DataFrame:
    """Transmission ratio and error over one input turn, by the exact solver (the paper's Fig. 2).

    Two curves for one combination: its worst Monte Carlo sample (largest fluctuation,
    with its ring pins' ``ring_error`` and its parts' ``placement`` if the study tolerances
    them) and the uniform worst case (every tooth at the zone limit, every ring pin at its
    thinnest, every part in place; one pitch repeated).
    """
    from ..model.kinematics import ARCSEC_PER_RAD

    drive = study.drive
    pg, bg = cell["profile_grade"], cell["bore_grade"]
    curves = []
    ring = None if ring_error is None else np.asarray(ring_error, float)[None, :]
    sample = solve(drive, np.asarray(worst_profile_error, float)[None, :], ring_error=ring, placement=placement)
    curves.append(("worst sample", np.atleast_2d(sample.input_angle)[0], sample.ratio[0], sample.transmission_error[0]))
    delta = study.profile_floor(pg) + study.zones(pg, bg)[0] + study.ring_pin_range[1]
    uniform = solve(drive, delta)
    pitches = drive.ring_pins
    angle = (uniform.input_angle[:-1][None, :] + 2 * np.pi / pitches * np.arange(pitches)[:, None]).ravel()
    angle = np.append(angle, 2 * np.pi)
    ratio = np.append(np.tile(uniform.ratio[0][:-1], pitches), uniform.ratio[0][-1])
    te = np.append(np.tile(uniform.transmission_error[0][:-1], pitches), uniform.transmission_error[0][-1])
    curves.append(("uniform worst case", angle, ratio, te))
    frames = []
    for name, phi, i_ratio, error in curves:
        finite = np.isfinite(error)
        reference = np.mean(error[finite]) if finite.any() else 0.0
        frames.append(
            pd.DataFrame(
                {
                    "curve": name,
                    "profile_grade": pg,
                    "bore_grade": bg,
                    "sample": int(cell["worst_sample"]) if name == "worst sample" else -1,
                    "input_angle_deg": np.degrees(phi),
                    "ratio": i_ratio,
                    "te_arcsec": (error - reference) * ARCSEC_PER_RAD,
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


def _patterns(z1: int) -> dict[str, np.ndarray]:
    """Structured profile-error patterns, as fractions of the zone, tooth by tooth."""
    j = np.arange(z1)
    return {
        "uniform at the zone limit (the paper's case)": np.ones(z1),
        "alternating thick and thin teeth": (j % 2).astype(float),
        "alternating thin and thick teeth": 1.0 - j % 2,
        "one tooth without error, the rest at the limit": np.where(j == 0, 0.0, 1.0),
        "one tooth at the limit, the rest without error": np.where(j == 0, 1.0, 0.0),
        "two at the limit, two without error": ((j // 2) % 2).astype(float),
        "every third tooth at the limit": (j % 3 == 0).astype(float),
        "every third tooth without error": (j % 3 != 0).astype(float),
        "half the disc at the limit": (j < z1 // 2).astype(float),
        "a ramp over the disc": j / max(1, z1 - 1),
        "one sine period over the disc": 0.5 + 0.5 * np.sin(2 * np.pi * j / z1),
    }


def worst_case_search(study, profile_grade: int, bore_grade: int, solver=None, starts=None, steps: int = 6) -> dict:
    """The error pattern inside the zones that maximises fluctuation, and lost motion.

    Structured patterns first (alternating thick and thin teeth and the like, every
    bore at its limit), plus any ``starts`` (say the Monte Carlo's worst samples: profile
    errors, bore clearance errors and, where toleranced, ring-pin shortfalls, as
    :func:`montecarlo.mc.chunks.solver_errors` gives them); then a greedy local search from
    the best: each step tries moving every feature to the other end of its zone, one at a
    time, and keeps the best move, until no move helps or ``steps`` are spent. Toleranced
    ring pins are features of the search (each pin's shortfall, docs/model.md §2.3); output
    pins sit at their thinnest, their shortfall added to every bore's clearance.
    Candidates go through the fast solver in batches (moves it cannot vouch for are passed
    over); the winners are confirmed by the exact solver.
    """
    from ..fast.solver import FastSolver

    drive = study.drive
    z1 = drive.z1
    bores = drive.output.output_pins if drive.output is not None else 0
    pins = drive.ring_pins if study.ring_pin_fit is not None else 0
    pz, bz = study.zones(profile_grade, bore_grade)
    offset = study.profile_floor(profile_grade)
    ring_low, ring_high = study.ring_pin_range
    clear = study.bore_offset(bore_grade) + study.output_pin_range[1]  # the bores' smallest clearance error
    if solver is None or solver.profile_limit < offset + pz + ring_high:
        solver = FastSolver(drive, offset + pz + ring_high)
    # A pattern: the fractions of each zone, lobes, then bores, then ring pins (1: the far end).
    patterns = {name: np.concatenate([p, np.ones(bores), np.ones(pins)]) for name, p in _patterns(z1).items()}
    if bores:
        patterns["uniform profile at the limit, alternating bores"] = np.concatenate(
            [np.ones(z1), np.arange(bores) % 2, np.ones(pins)]
        )
    if pins:
        patterns["uniform profile at the limit, alternating ring pins"] = np.concatenate(
            [np.ones(z1 + bores), np.arange(pins) % 2]
        )

    def fraction(value, low: float, width: float, count: int) -> np.ndarray:
        if width <= 0:
            return np.ones(count)
        return np.clip((np.asarray(value, float) - low) / width, 0, 1)

    for k, start in enumerate(starts or []):
        ring = start[3] if len(start) > 3 and start[3] is not None else None
        parts = [
            fraction(start[0], offset, pz, z1) if pz > 0 else np.zeros(z1),
            fraction(start[1], clear, bz, bores) if bores else np.zeros(0),
            fraction(ring, ring_low, ring_high - ring_low, pins) if pins and ring is not None else np.ones(pins),
        ]
        patterns[f"Monte Carlo sample {start[2]}" if len(start) > 2 else f"start {k}"] = np.concatenate(parts)
    evaluations = 0

    def split(fractions: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        profile = offset + pz * fractions[:, :z1]
        bore_error = clear + bz * fractions[:, z1 : z1 + bores] if bores else None
        ring = ring_low + (ring_high - ring_low) * fractions[:, z1 + bores :] if pins else None
        return profile, bore_error, ring

    def evaluate(fractions: np.ndarray, fallback: bool = True) -> dict:
        nonlocal evaluations
        evaluations += len(fractions)
        profile, bore_error, ring = split(fractions)
        return solver.solve(profile, bore_error, ring_error=ring, fallback=fallback)

    names = list(patterns)
    table = np.array([patterns[n] for n in names])
    first = evaluate(table)
    # The paper's case, exactly: every lobe at the zone's far end, every pin at its thinnest.
    uniform = solve(drive, offset + pz + ring_high, clear + bz if bores else None)
    out: dict = {"profile_grade": profile_grade, "bore_grade": bore_grade}
    for metric in ("fluctuation_percent", "lost_motion_arcmin"):
        if metric == "lost_motion_arcmin" and not bores:
            continue
        values = np.nan_to_num(first[metric], nan=-np.inf)
        best = int(np.argmax(values))
        current, value, label = table[best].copy(), float(values[best]), names[best]
        taken = 0
        # The features a move may change: the lobes and the ring pins, and for lost motion the bores.
        movable = np.concatenate([np.arange(z1), z1 + bores + np.arange(pins)])
        if metric == "lost_motion_arcmin":
            movable = np.arange(z1 + bores + pins)
        while taken < steps and math.isfinite(value):
            moves = np.repeat(current[None, :], movable.size, axis=0)
            moves[np.arange(movable.size), movable] = np.where(current[movable] >= 0.5, 0.0, 1.0)
            # Moves the tables cannot vouch for are passed over (the exact solver would
            # cost seconds each); the pattern kept is confirmed exactly below.
            tried = np.nan_to_num(evaluate(moves, fallback=False)[metric], nan=-np.inf)
            k = int(np.argmax(tried))
            if not tried[k] > value * (1 + 1e-9):
                break
            current, value, taken = moves[k], float(tried[k]), taken + 1
        if taken:
            label = f"{label}, then {taken} local move{'s' if taken > 1 else ''}"
        profile, clearance, ring = split(current[None, :])
        exact = float(getattr(solve(drive, profile, clearance, ring_error=ring), metric)[0])
        out[metric] = {
            "uniform": float(getattr(uniform, metric)[0]),
            "search": exact,
            "pattern": label,
            "profile_error_mm": profile[0].tolist(),
            "bore_error_mm": clearance[0].tolist() if bores else None,
            **({"ring_pin_error_mm": ring[0].tolist()} if pins else {}),
        }
    out["evaluations"] = evaluations
    out["patterns_tried"] = names
    return out
