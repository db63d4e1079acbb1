"""The run folder's JSON records: ``summary.json``, values made JSON-safe, the git commit for
provenance.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from ..analysis.decisions import borderline
from ..errors import RunRefused
from ..mc.study import MINIMUM_LIMITS, Study
from ..model.loaded import Load


def git_commit() -> str | None:
    """The commit of the checkout the package runs from, if it is one."""
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def read_json(path: Path, missing_ok: bool = False) -> dict | None:
    """A JSON object from ``path``; None where it is missing or damaged (``missing_ok``)."""
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
        if isinstance(value, dict):
            return value
    except (OSError, ValueError):
        pass
    if missing_ok:
        return None
    raise RunRefused(f"{path}: missing or damaged; run with --force to compute the run afresh")


def json_default(value):
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def json_safe(value):
    """JSON-ready: NaN as null, infinities as "inf"/"-inf", numpy scalars and arrays as Python."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "tolist"):
        return json_safe(value.tolist())
    if isinstance(value, float):
        if value != value:
            return None
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
    return value


UNITS = {
    "fluctuation_percent": "%",
    "te_pp_arcsec": "arcsec",
    "lost_motion_arcmin": "arcmin",
    "phi0_rad": "rad",
    "dphi_rad": "rad",
    "yield": "share of drives, 0–1",
    "cost": "relative cost units",
    "zones_mm": "mm",
    "loaded_lost_motion_arcmin": "arcmin",
    "torsional_stiffness_nm_per_arcmin": "N·m/arcmin",
    "loaded_te_pp_arcsec": "arcsec",
    "max_pin_force_n": "N",
    "pins_in_contact_min": "ring pins",
    "pins_in_contact_max": "ring pins",
}
"""The unit of every figure in ``summary.json`` whose key does not carry its own."""


def drive_record(study: Study) -> dict:
    """The drive as numbers with their units in the keys (docs/model.md §2)."""
    drive = study.drive
    record = {
        "z1": drive.z1,
        "ring_pins": drive.ring_pins,
        "module_mm": drive.module,
        "pin_circle_radius_mm": drive.pin_circle_radius,
        "eccentricity_mm": drive.eccentricity,
        "pin_radius_mm": drive.pin_radius,
        "pitch_diameter_mm": drive.pitch_diameter,
        "profile_modification_mm": study.profile_modification,
    }
    if drive.output is not None:
        o = drive.output
        record |= {
            "output_pins": o.output_pins,
            "output_pin_diameter_mm": o.output_pin_diameter,
            "bolt_circle_diameter_mm": o.bolt_circle_diameter,
            "bore_diameter_mm": o.bore_diameter,
            "designed_bore_clearance_mm": drive.designed_bore_clearance,
        }
    return record


def load_record(load: Load) -> dict:
    """The load and the contacts' material (docs/model.md §8), the test torque resolved."""
    return {
        "rated_torque_nm": load.rated_torque_nm,
        "test_torque_nm": load.test_torque,
        "face_width_mm": load.face_width_mm,
        "contact_law": load.contact_law,
        "contact_stiffness_n_per_mm": load.contact_stiffness_n_per_mm,
        "youngs_modulus_mpa": load.youngs_modulus_mpa,
        "poisson_ratio": load.poisson_ratio,
    }


def tolerances_record(study: Study) -> dict:
    """What was sampled: grades, their zones, the distributions and the tooth-to-tooth share."""

    def distribution(d) -> dict:
        record = {"kind": d.kind}
        if d.kind == "normal":
            record |= {"cp": d.cp, "cpk": d.cpk}
        if d.kind == "empirical":
            record["measured_fractions"] = len(d.fractions)
        return record

    return {
        "profile_grades": list(study.profile_grades),
        "bore_grades": list(study.bore_grades),
        "zones_mm": {
            f"{p}-{b}": list(study.zones(p, b)) for p in study.profile_grades for b in study.bore_grades
        },  # profile zone δ_max, bore zone Δd_max of each combination
        "profile_distribution": distribution(study.profile_distribution),
        "bore_distribution": distribution(study.bore_distribution),
        "tooth_to_tooth": study.tooth_to_tooth,
        "profile_zone": "centred" if study.profile_centred else "removed",
        "fits": fits_record(study),
        **({"places": places_record(study)} if study.places_toleranced else {}),
        # How each toleranced pin and place spreads over its zone (its own, or the pins' or the places').
        "distributions": {name: distribution(study.distribution_of(name)) for name in study.features},
        "sampling": study.sampling,
        "cost": {
            "profile": {str(g): c for g, c in study.profile_cost.items()},
            "bore": {str(g): c for g, c in study.bore_cost.items()},
        },
    }


def fits_record(study: Study) -> dict:
    """The ISO 286 classes of the bores and of any toleranced pins, with what each allows:
    the bores' smallest radial clearance error per grade, each pin's radius shortfall
    ``[least, most]`` [mm] (docs/model.md §2.3)."""
    record: dict = {"bore": f"{study.bore_fit}{{grade}}"}
    if study.drive.output is not None:
        record["bore_offset_mm"] = {str(g): study.bore_offset(g) for g in study.bore_grades}
    if study.ring_pin_fit is not None:
        record["ring_pin"] = study.ring_pin_fit
        record["ring_pin_shortfall_mm"] = list(study.ring_pin_range)
    if study.output_pin_fit is not None and study.drive.output is not None:
        record["output_pin"] = study.output_pin_fit
        record["output_pin_shortfall_mm"] = list(study.output_pin_range)
    if study.pins_toleranced:
        kind = study.pin_distribution.kind
        record["pin_distribution"] = {"kind": kind} | (
            {"cp": study.pin_distribution.cp, "cpk": study.pin_distribution.cpk} if kind == "normal" else {}
        )
    return record


def places_record(study: Study) -> dict:
    """The parts' places a study tolerances (docs/model.md §6.7), each as the study gives it
    with what it allows [mm], and how they spread over their zones."""
    record: dict = {}
    if study.pin_position:
        record["pin_position_mm"] = study.pin_position
    if study.pin_circle_fit is not None:
        record["pin_circle_fit"] = study.pin_circle_fit
        record["pin_circle_radius_error_mm"] = list(study.pin_circle_range)
    if study.eccentricity_tolerance:
        record["eccentricity_tolerance_mm"] = study.eccentricity_tolerance
    if study.bore_position and study.drive.output is not None:
        record["bore_position_mm"] = study.bore_position
    if study.output_pin_position and study.drive.output is not None:
        record["output_pin_position_mm"] = study.output_pin_position
    if study.bolt_circle_fit is not None and study.drive.output is not None:
        record["bolt_circle_fit"] = study.bolt_circle_fit
        record["bolt_circle_radius_error_mm"] = list(study.bolt_circle_range)
    kind = study.place_distribution.kind
    record["distribution"] = {"kind": kind} | ({"cp": study.place_distribution.cp} if kind == "normal" else {})
    return record


def summary(
    study: Study, cells: list[dict], chosen: dict | None, reason: str | None, decisions: dict | None = None
) -> dict:
    """``summary.json``: the study as run, its cells and the recommendation (or why there is
    none), with the units of its figures: a report is made from it alone."""
    return {
        "study": study.name,
        "title": study.title,
        "seed": study.seed,
        "samples": study.samples,
        "until_decided": study.until_decided,
        "max_samples": study.sample_cap,
        "overrides": list(study.overrides),
        "units": UNITS,
        "drive": json_safe(drive_record(study)),
        "tolerances": json_safe(tolerances_record(study)),
        "limits": {
            "fluctuation_percent": study.limits.fluctuation_percent,
            "lost_motion_arcmin": study.limits.lost_motion_arcmin,
            **{
                k: v for k, v in study.limits.bounds().items() if k not in ("fluctuation_percent", "lost_motion_arcmin")
            },
            "least": sorted(MINIMUM_LIMITS & set(study.limits.bounds())),  # limits that are least values
            "target_yield": study.limits.target_yield,
            "confidence": study.limits.confidence,
        },
        **({"load": load_record(study.load)} if study.load is not None else {}),
        "yield_interval": {
            "method": "wilson" if study.sampling == "random" else "student t over scrambled Sobol' replicates",
            "confidence": study.limits.confidence,
        },
        "sampling": study.sampling,
        "cells": json_safe(cells),
        "recommended": json_safe(chosen),
        "borderline": json_safe(borderline(study, cells, chosen)),
        **({"reason": reason} if chosen is None else {}),
        **({"analysis": json_safe(decisions)} if decisions is not None else {}),
    }
