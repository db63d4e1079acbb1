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
    d = study.profile_modification + pz
    bores = drive.output is not None
    both = solve(drive, d, bz if bores else None)
    views = {"worst_case": {"fluctuation_percent": float(both.fluctuation_percent[0])}}
    if bores:
        views["worst_case"]["lost_motion_arcmin"] = float(both.lost_motion_arcmin[0])
        base = solve(drive, study.profile_modification, 0.0).lost_motion_arcmin[0]
        profile_only = solve(drive, d, 0.0).lost_motion_arcmin[0] - base
        bore_only = solve(drive, study.profile_modification, bz).lost_motion_arcmin[0] - base
        views["rss"] = {
            "fluctuation_percent": views["worst_case"]["fluctuation_percent"],
            "lost_motion_arcmin": float(base + math.hypot(profile_only, bore_only)),
            "lost_motion_profile_arcmin": float(profile_only),
            "lost_motion_bore_arcmin": float(bore_only),
        }
    else:
        views["rss"] = {"fluctuation_percent": views["worst_case"]["fluctuation_percent"]}
    if cell is not None:
        views["monte_carlo"] = {
            name: {q: cell.get(f"{name}_{q}") for q in ("p50", "p95", "max")}
            for name in ("fluctuation_percent", "lost_motion_arcmin")
        }
    return views
