"""Two runs side by side (``montecarlo compare RUN_A RUN_B``): what a what-if changed.

Read from each run folder's ``summary.json`` alone: the study values that differ (limits,
target, grades, distributions, the what-if values given with ``--set``), the verdict of
each, and every grade combination's yield in both, with the change in percentage points.
"""

from __future__ import annotations

import csv
from pathlib import Path

from ..io.files import atomic_write
from ..mc.study import split_overrides
from .html import ReportError, read_run_json

COLUMNS = (
    "profile_grade", "bore_grade", "cost_a", "cost_b", "yield_a", "yield_b", "change_points", "low_a", "low_b",
    "meets_target_a", "meets_target_b",
)  # fmt: skip


def _summary(folder: Path) -> dict:
    path = folder / "summary.json"
    if not path.is_file():
        raise ReportError(f"{folder}: no summary.json; not a finished run folder (run the study first)")
    value = read_run_json(path)
    if "cells" not in value:
        raise ReportError(f"{path}: not a run's summary (no cells)")
    return value


def _verdict(summary: dict) -> str:
    chosen = summary.get("recommended")
    if not chosen:
        return "no recommendation"
    return (
        f"IT{chosen['profile_grade']} profile, IT{chosen['bore_grade']} bores, cost {chosen['cost']:.2f}, "
        f"yield {100 * chosen['yield']:.1f} % (lower bound {100 * chosen['yield_ci_low']:.1f} %)"
    )


def _settings(summary: dict) -> dict[str, object]:
    """The study values a verdict depends on, flat, for the differences."""
    flat: dict[str, object] = {f"limits.{k}": v for k, v in summary.get("limits", {}).items()}
    tolerances = summary.get("tolerances", {})
    for key in ("profile_grades", "bore_grades", "tooth_to_tooth", "sampling", "profile_distribution",
                "bore_distribution", "profile_zone"):  # fmt: skip
        if key in tolerances:
            flat[f"tolerances.{key}"] = tolerances[key]
    fits = tolerances.get("fits", {})
    for key in ("bore", "ring_pin", "output_pin"):  # the classes, one line each
        flat[f"tolerances.fits.{key}"] = fits.get(key, "H{grade}" if key == "bore" else None)
    flat["tolerances.fits.pin_distribution"] = fits.get("pin_distribution", {}).get("kind")
    places = tolerances.get("places", {})  # the parts' places, one line each (absent: every part in place)
    for key in ("pin_position_mm", "pin_circle_fit", "eccentricity_tolerance_mm", "bore_position_mm",
                "output_pin_position_mm", "bolt_circle_fit"):  # fmt: skip
        flat[f"tolerances.{key}"] = places.get(key)
    flat["tolerances.place_distribution"] = places.get("distribution", {}).get("kind")
    for name, spread in tolerances.get("distributions", {}).items():  # each toleranced feature's own
        flat[f"tolerances.{name}_distribution"] = " ".join(
            f"{key} {value:g}" if isinstance(value, float) else str(value)
            for key, value in spread.items() if value is not None
        )  # fmt: skip
    if "cost" in tolerances:
        flat["cost"] = tolerances["cost"]
    flat.update({f"drive.{k}": v for k, v in summary.get("drive", {}).items()})
    load = summary.get("load")  # absent: a rigid study
    for key in ("rated_torque_nm", "test_torque_nm", "face_width_mm", "contact_law", "contact_stiffness_n_per_mm",
                "youngs_modulus_mpa", "poisson_ratio"):  # fmt: skip
        flat[f"load.{key}"] = None if load is None else load.get(key)
    for key in ("samples", "seed", "until_decided", "max_samples"):
        flat[f"study.{key}"] = summary.get(key)
    return flat


def compare(run_a: Path, run_b: Path) -> tuple[list[str], list[dict]]:
    """The lines to print and the rows of every combination (:data:`COLUMNS`)."""
    a, b = _summary(run_a), _summary(run_b)
    lines = [f"A: {run_a} ({a.get('study')}): {_verdict(a)}", f"B: {run_b} ({b.get('study')}): {_verdict(b)}"]
    for name, summary in (("A", a), ("B", b)):
        given, swept = split_overrides(summary.get("overrides", ()))  # a sweep's grades are not a --set
        if given:
            lines.append(f"{name} what-if: " + ", ".join(f"--set {o}" for o in given))
        if swept:
            lines.append(f"{name} swept grades: " + ", ".join(o.replace("_grade=", " IT") for o in swept))
    settings_a, settings_b = _settings(a), _settings(b)
    for key in sorted(set(settings_a) | set(settings_b)):
        if settings_a.get(key) != settings_b.get(key):
            lines.append(f"changed {key}: {settings_a.get(key)} → {settings_b.get(key)}")
    grades = [
        (c["profile_grade"], c["bore_grade"]) if c else None for c in (a.get("recommended"), b.get("recommended"))
    ]
    if grades[0] == grades[1]:
        lines.append("the recommended grades are the same" if grades[0] else "neither run has a recommendation")
    else:
        named = [f"IT{g[0]}/IT{g[1]}" if g else "none" for g in grades]
        lines.append(f"the recommendation changed: {named[0]} → {named[1]}")
    cells_a = {(c["profile_grade"], c["bore_grade"]): c for c in a["cells"]}
    cells_b = {(c["profile_grade"], c["bore_grade"]): c for c in b["cells"]}
    target_a = a.get("limits", {}).get("target_yield")
    target_b = b.get("limits", {}).get("target_yield")
    rows = []
    for key in sorted(set(cells_a) | set(cells_b)):
        ca, cb = cells_a.get(key), cells_b.get(key)
        ya, yb = (c["yield"] if c else None for c in (ca, cb))
        rows.append({
            "profile_grade": key[0], "bore_grade": key[1],
            "cost_a": ca["cost"] if ca else None, "cost_b": cb["cost"] if cb else None,
            "yield_a": ya, "yield_b": yb,
            "change_points": None if ya is None or yb is None else 100 * (yb - ya),
            "low_a": ca["yield_ci_low"] if ca else None, "low_b": cb["yield_ci_low"] if cb else None,
            "meets_target_a": None if ca is None else ca["yield_ci_low"] >= target_a,
            "meets_target_b": None if cb is None else cb["yield_ci_low"] >= target_b,
        })  # fmt: skip
    return lines, rows


def format_rows(rows: list[dict]) -> list[str]:
    """The combinations as aligned text, yields in %, the change in percentage points."""

    def pct(value) -> str:
        return "–" if value is None else f"{100 * value:5.1f} %"

    out = [f"{'grades':>9}  {'yield A':>8}  {'yield B':>8}  {'change':>9}  target met A/B"]
    for r in rows:
        change = "–" if r["change_points"] is None else f"{r['change_points']:+.1f} pt"
        met = "/".join("–" if m is None else ("yes" if m else "no") for m in (r["meets_target_a"], r["meets_target_b"]))
        out.append(
            f"{'IT' + str(r['profile_grade']) + '/IT' + str(r['bore_grade']):>9}  {pct(r['yield_a']):>8}  "
            f"{pct(r['yield_b']):>8}  {change:>9}  {met}"
        )
    return out


def write_rows(path: Path, rows: list[dict]) -> None:
    def write(temporary: Path) -> None:
        with temporary.open("w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=list(COLUMNS), lineterminator="\n")
            writer.writeheader()
            writer.writerows({k: ("" if v is None else v) for k, v in r.items()} for r in rows)

    atomic_write(path, write)
