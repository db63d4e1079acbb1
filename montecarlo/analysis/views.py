"""The views a tolerance engineer compares with the Monte Carlo answer: worst case (every
feature at its limit) and root-sum-square.
"""

from __future__ import annotations

import math

from ..model.kinematics import solve


def stack_views(study, profile_grade: int, bore_grade: int, cell: dict | None = None) -> dict:
    """Worst-case, RSS and Monte Carlo views of one combination, as a tolerance engineer reads them.

    * worst case: every tooth at ``δ_max`` and every bore at ``Δd_max`` (the paper's case);
    * RSS: the profile-only and bore-only worst cases combined root-sum-square (lost
      motion; the fluctuation has one contributor, so RSS equals worst case);
    * Monte Carlo: the run's median, 95 % quantile and maximum.
    """
    drive = study.drive
    pz, bz = study.zones(profile_grade, bore_grade)
    # Each feature from its least-play limit to its most-play one; toleranced pins too (a
    # uniform ring-pin shortfall is the equal profile offset, an output pin's adds to its
    # bore's clearance: docs/model.md §2.3).
    ring_low, ring_high = study.ring_pin_range
    pin_low, pin_high = study.output_pin_range
    floor, bore_floor = study.profile_floor(profile_grade), study.bore_offset(bore_grade)
    d = floor + pz + ring_high
    bores = drive.output is not None
    both = solve(drive, d, bore_floor + bz + pin_high if bores else None)
    views = {"worst_case": {"fluctuation_percent": float(both.fluctuation_percent[0])}}
    if bores:
        views["worst_case"]["lost_motion_arcmin"] = float(both.lost_motion_arcmin[0])
        d0, c0 = floor + ring_low, bore_floor + pin_low

        def alone(profile: float, clearance: float) -> float:
            return float(solve(drive, profile, clearance).lost_motion_arcmin[0] - base)

        base = solve(drive, d0, c0).lost_motion_arcmin[0]
        parts = {"profile": alone(d0 + pz, c0), "bore": alone(d0, c0 + bz)}
        if study.ring_pin_fit is not None:
            parts["ring_pins"] = alone(d0 + ring_high - ring_low, c0)
        if study.output_pin_fit is not None:
            parts["output_pins"] = alone(d0, c0 + pin_high - pin_low)
        views["rss"] = {
            "fluctuation_percent": views["worst_case"]["fluctuation_percent"],
            "lost_motion_arcmin": float(base + math.hypot(*parts.values())),
            **{f"lost_motion_{name}_arcmin": value for name, value in parts.items()},
        }
    else:
        views["rss"] = {"fluctuation_percent": views["worst_case"]["fluctuation_percent"]}
    if cell is not None:
        views["monte_carlo"] = {
            name: {q: cell.get(f"{name}_{q}") for q in ("p50", "p95", "max")}
            for name in ("fluctuation_percent", "lost_motion_arcmin")
        }
    return views
