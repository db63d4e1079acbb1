"""Parts off their places in a study's samples (docs/model.md §2.4, §6.7).

Each toleranced part gets its place from uniform variates, as the profile and the pins get
theirs (:mod:`montecarlo.mc.sampling`), in one fixed layout per study (:func:`layout`):

* a **position zone** of diameter ``t`` (ISO 1101, each ring pin about its true place,
  each bore on the disc, each output pin on the flange): two variates a part, the distance
  from the true place ``ρ`` and its direction. Uniform over the zone's area,
  ``ρ = (t/2)·sqrt(u)``; normal, a centred circular normal of ``σ = (t/2)/(3 cp)`` cut at
  the zone, ``ρ = σ·sqrt(−2 ln(1 − u·(1 − exp(−(t/2)²/2σ²))))``. Out from the circle and on
  along it: ``ρ cos α`` and ``ρ sin α``.
* a **circle's diameter** in an ISO 286 class (the housing's pin circle, the flange's bolt
  circle): one variate, every pin of the circle out by half the diameter's deviation;
* the **eccentricity** within ``e ± t``: one variate.

A sample's row keeps what it drew (:func:`place_columns`), and :func:`placement_of` turns
rows into the solvers' :class:`montecarlo.model.places.Placement`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..model.places import Placement
from .sampling import Distribution
from .study import Study

CIRCLES = ("pin_circle_error_mm", "bolt_circle_error_mm")
POSITIONS = (("pin_radial_mm", "pin_tangential_mm"), ("bore_radial_mm", "bore_tangential_mm"),
             ("output_pin_radial_mm", "output_pin_tangential_mm"))  # fmt: skip
PLACE_COLUMNS = ("pin_circle_error_mm", "pin_radial_mm", "pin_tangential_mm", "eccentricity_error_mm",
                 "bore_radial_mm", "bore_tangential_mm", "output_pin_radial_mm", "output_pin_tangential_mm",
                 "bolt_circle_error_mm")  # fmt: skip
"""Every sampled place a sample's row can hold (a circle's or the eccentricity's error one
number, a part's displacement one per part) [mm]."""
GROUPS = {"pin_circle_error_mm": "pin circle", "pin_radial_mm": "ring-pin positions",
          "eccentricity_error_mm": "eccentric", "bore_radial_mm": "bore positions",
          "output_pin_radial_mm": "output-pin positions", "bolt_circle_error_mm": "bolt circle"}  # fmt: skip
"""The feature group of each sampled place, for the contributions (:mod:`montecarlo.analysis.contributions`):
each toleranced feature one, as a planner buys them."""
FEATURES = {"pin_circle_error_mm": "pin_circle", "pin_radial_mm": "pin_position",
            "eccentricity_error_mm": "eccentricity", "bore_radial_mm": "bore_position",
            "output_pin_radial_mm": "output_pin_position", "bolt_circle_error_mm": "bolt_circle"}  # fmt: skip
"""The feature (:data:`montecarlo.mc.study.SWEPT`) of each sampled place: its distribution's."""


def layout(study: Study) -> list[tuple[str, int]]:
    """The variates a sample draws for its places, in order: ``(column, count)``, a position
    zone's under its radial column, two a part (distances, then directions)."""
    drive = study.drive
    n = drive.ring_pins
    bores = drive.output.output_pins if drive.output is not None else 0
    parts = []
    if study.pin_circle_fit is not None:
        parts.append(("pin_circle_error_mm", 1))
    if study.pin_position > 0:
        parts.append(("pin_radial_mm", 2 * n))
    if study.eccentricity_tolerance > 0:
        parts.append(("eccentricity_error_mm", 1))
    if bores and study.bore_position > 0:
        parts.append(("bore_radial_mm", 2 * bores))
    if bores and study.output_pin_position > 0:
        parts.append(("output_pin_radial_mm", 2 * bores))
    if bores and study.bolt_circle_fit is not None:
        parts.append(("bolt_circle_error_mm", 1))
    return parts


def place_columns(study: Study) -> tuple[str, ...]:
    """The place columns of a study's samples."""
    columns = []
    for name, _ in layout(study):
        pair = next((p for p in POSITIONS if p[0] == name), None)
        columns += list(pair) if pair else [name]
    return tuple(columns)


def variates(study: Study) -> int:
    """How many uniform variates a sample's places take."""
    return sum(count for _, count in layout(study))


def places_from_uniform(study: Study, u: np.ndarray) -> dict[str, np.ndarray]:
    """Each sampled place of samples whose variates are ``u`` ``(S, variates)`` [mm]: circles
    and the eccentricity ``(S,)``, parts' displacements ``(S, count)`` (:data:`PLACE_COLUMNS`),
    each feature over its zone by its own distribution (:meth:`Study.distribution_of`)."""
    out: dict[str, np.ndarray] = {}
    first = 0
    for name, count in layout(study):
        part = u[:, first : first + count]
        first += count
        dist = study.distribution_of(FEATURES[name])
        if name in CIRCLES:
            low, high = study.pin_circle_range if name == CIRCLES[0] else study.bolt_circle_range
            out[name] = low + (high - low) * dist.quantile(part[:, 0])
        elif name == "eccentricity_error_mm":
            t = study.eccentricity_tolerance
            out[name] = -t + 2 * t * dist.quantile(part[:, 0])
        else:
            zone = {"pin_radial_mm": study.pin_position, "bore_radial_mm": study.bore_position,
                    "output_pin_radial_mm": study.output_pin_position}[name]  # fmt: skip
            half = count // 2
            rho = _distance(zone / 2, dist, part[:, :half])
            angle = 2 * np.pi * part[:, half:]
            radial, tangential = next(p for p in POSITIONS if p[0] == name)
            out[radial], out[tangential] = rho * np.cos(angle), rho * np.sin(angle)
    return out


def _distance(radius: float, dist: Distribution, u: np.ndarray) -> np.ndarray:
    """Distance from the true place, inside a zone of ``radius``, for variates ``u``."""
    if dist.kind == "normal":
        sigma = radius / (3 * dist.cp)
        return sigma * np.sqrt(-2 * np.log1p(-u * -np.expm1(-(radius**2) / (2 * sigma**2))))
    return radius * np.sqrt(u)  # uniform over the zone's area


def draw_places(generator: np.random.Generator, samples: int, study: Study) -> dict[str, np.ndarray]:
    """One block's places (:func:`places_from_uniform`) from ``generator``
    (:func:`montecarlo.mc.sampling.place_generator`)."""
    return places_from_uniform(study, generator.random((samples, variates(study))))


def placement_of(study: Study, rows: Mapping) -> Placement | None:
    """The solvers' placement of samples whose place columns are ``rows`` (a frame of a
    study's samples, or :func:`places_from_uniform`'s columns); None without places."""
    columns = [name for name in place_columns(study) if name in rows]
    if not columns:
        return None

    def stacked(name: str) -> np.ndarray:
        values = rows[name]
        values = values.to_numpy() if hasattr(values, "to_numpy") else values
        return np.stack(values) if len(values) and np.ndim(values[0]) else np.asarray(values, dtype=float)

    cases = len(rows[columns[0]])
    drive = study.drive
    values = {}
    pins = stacked("pin_radial_mm") if "pin_radial_mm" in rows else np.zeros((cases, drive.ring_pins))
    if "pin_circle_error_mm" in rows:
        pins = pins + stacked("pin_circle_error_mm")[:, None]
    values["pin_radial"] = pins
    if "pin_tangential_mm" in rows:
        values["pin_tangential"] = stacked("pin_tangential_mm")
    if "eccentricity_error_mm" in rows:
        values["eccentricity_error"] = stacked("eccentricity_error_mm")
    if drive.output is not None:
        for name in ("bore_radial", "bore_tangential", "output_pin_tangential"):
            if f"{name}_mm" in rows:
                values[name] = stacked(f"{name}_mm")
        outputs = stacked("output_pin_radial_mm") if "output_pin_radial_mm" in rows else None
        if "bolt_circle_error_mm" in rows:
            shift = np.repeat(stacked("bolt_circle_error_mm")[:, None], drive.output.output_pins, axis=1)
            outputs = shift if outputs is None else outputs + shift
        if outputs is not None:
            values["output_pin_radial"] = outputs
    return Placement.of(drive, cases, **values)
