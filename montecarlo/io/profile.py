"""The disc to cut: its profile, bores and centre as DXF (wire EDM, the measuring room) and SVG.

The profile is the disc's edge, the pin-centre curve moved in by the pin radius and by the
designed equidistant modification (docs/model.md §2.2): ``P(θ) = C(θ) − (rp + δ)·n(θ)``. It
is written as a closed polyline whose chords stay within a chord tolerance of the exact curve
(default 0.1 µm): the parameter step at each point is the one whose sagitta,
``L²/(8ρ)`` for a chord ``L`` on a curve of radius ``ρ``, is the tolerance. The tolerance zone
of a grade is the second limit of the profile, ``δ_max`` further in (docs/model.md §6.1); the
bores are circles at the designed diameter and at the zone's largest clearance.

Layers: ``PROFILE`` (designed), ``PROFILE_ZONE`` (the zone's inner limit), ``BORES``,
``BORES_ZONE`` and ``CENTRE``. Lengths in millimetres, in the disc's own frame
(docs/model.md §2.1: lobe 0 at angle 0).
"""

from __future__ import annotations

import math
from html import escape
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..model.contact import curve
from ..model.geometry import Drive
from ..model.kinematics import max_profile_error
from ..model.tolerances import bore_zone, grade_name, profile_zone
from .files import atomic_write, write_text

DEFAULT_CHORD_UM = 0.1
_GRID_PER_LOBE = 400  # parameter points per lobe on which the step is planned
_SAFETY = 0.9  # of the step whose sagitta is the tolerance


def edge(drive: Drive, offset: float, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and derivatives ``dP/dθ`` ``(M, 2)`` of the disc's edge moved in by ``offset``
    [mm] (the designed modification, plus a profile error) at parameters ``theta``."""
    n, r, e, d = float(drive.ring_pins), drive.pin_circle_radius, drive.eccentricity, drive.pin_radius + offset
    values = np.array([curve(n, r, e, float(t), d) for t in np.asarray(theta, dtype=float).ravel()])
    return values[:, :2], values[:, 2:]


def outline(drive: Drive, offset: float, chord: float) -> tuple[np.ndarray, np.ndarray]:
    """The closed edge ``(M, 2)`` [mm] (first point not repeated) whose chords deviate from the
    exact curve by at most ``chord`` [mm], and the curve parameter of each point ``(M,)``."""
    grid = np.linspace(0.0, 2 * np.pi, drive.z1 * _GRID_PER_LOBE + 1)
    h = 1e-6
    _, d0 = edge(drive, offset, grid)
    _, d1 = edge(drive, offset, grid + h)
    second = (d1 - d0) / h
    speed = np.hypot(d0[:, 0], d0[:, 1])
    curvature = np.abs(d0[:, 0] * second[:, 1] - d0[:, 1] * second[:, 0]) / speed**3
    radius = 1.0 / np.maximum(curvature, 1e-12)
    allowed = _SAFETY * np.sqrt(8.0 * radius * chord) / speed  # the step whose sagitta is the tolerance
    # Steps counted along the parameter: a point wherever the count passes a whole number,
    # on the smaller of the allowed steps of a grid interval's ends.
    per_interval = np.diff(grid) / np.minimum(allowed[:-1], allowed[1:])
    count = np.concatenate([[0.0], np.cumsum(per_interval)])
    points = max(math.ceil(count[-1]), 3 * drive.z1)
    theta = np.interp(np.linspace(0.0, count[-1], points + 1)[:-1], count, grid)
    xy, _ = edge(drive, offset, theta)
    return xy, theta


def check_zones(
    drive: Drive, modification: float, grade: int | str, bore_grade: int | str | None, centred: bool = False
) -> None:
    """Refuse a grade whose zone the model does not take (as a study's grades are refused):
    a profile zone not small against the eccentricity, a bore zone of half of it or more.
    ``centred``: the zone is centred on the designed profile (docs/model.md §6.6)."""
    limit = max_profile_error(drive)
    zone = profile_zone(drive, grade)
    if centred:
        modification -= zone / 2  # the zone's outer limit
    if modification < 0:
        raise InputError(
            f"--grade: a centred {grade_name(grade)} zone adds {-modification * 1000:g} µm of material beyond what the "
            "designed modification makes room for"
        )
    if modification + zone >= limit:
        raise InputError(
            f"--grade: {grade_name(grade)} allows {zone * 1000:g} µm of profile error, not small against the "
            f"eccentricity {drive.eccentricity:g} mm (the model needs less than {(limit - modification) * 1000:g} µm)"
        )
    reach = drive.min_convex_curvature_radius() - drive.pin_radius  # an edge offset further loops over itself
    if modification + zone >= reach:
        raise InputError(
            f"--grade: {grade_name(grade)} puts the zone's inner limit {(modification + zone) * 1000:g} µm in, "
            f"past the profile's smallest convex radius of curvature less the pin radius ({reach * 1000:g} µm): "
            "it would loop"
        )
    if drive.output is not None:
        option = "--bore-grade" if bore_grade is not None else "--grade"
        clearance = bore_zone(drive, bore_grade if bore_grade is not None else grade)
        if clearance >= drive.eccentricity / 2:
            raise InputError(
                f"{option}: allows {clearance * 1000:g} µm of bore clearance, not small against the eccentricity "
                f"{drive.eccentricity:g} mm (the model needs less than half of it)"
            )


def write_profile(
    drive: Drive, modification: float, grade: int | str, bore_grade: int | str | None, target: Path,
    chord: float = DEFAULT_CHORD_UM / 1000.0, title: str = "", centred: bool = False, bore_offset: float = 0.0,
) -> dict:  # fmt: skip
    """Write ``target`` (DXF) and the same drawing as SVG beside it (``.svg``); returns what
    was drawn: points of each curve, the zones [mm] and the file paths.

    The profile zone runs from the designed profile ``zone`` further in, or, ``centred``,
    half of it either side; the bores' zone starts ``bore_offset`` [mm] (radial, half the
    class's lower deviation) beyond the designed bore (docs/model.md §6.6)."""
    import ezdxf

    profile, _ = outline(drive, modification, chord)
    zone = profile_zone(drive, grade)
    low = modification - zone / 2 if centred else modification
    inner, _ = outline(drive, low + zone, chord)
    limits = [inner] + ([outline(drive, low, chord)[0]] if centred else [])
    doc = ezdxf.new("R2010", setup=True)
    doc.header["$INSUNITS"] = 4  # millimetres
    doc.header["$MEASUREMENT"] = 1  # metric
    for name, colour in (("PROFILE", 7), ("PROFILE_ZONE", 1), ("BORES", 7), ("BORES_ZONE", 1), ("CENTRE", 3)):
        doc.layers.add(name, color=colour)
    msp = doc.modelspace()
    msp.add_lwpolyline(profile.tolist(), close=True, dxfattribs={"layer": "PROFILE"})
    for limit in limits:
        msp.add_lwpolyline(limit.tolist(), close=True, dxfattribs={"layer": "PROFILE_ZONE"})
    circles = []
    if drive.output is not None:
        out = drive.output
        clearance = bore_zone(drive, bore_grade if bore_grade is not None else grade)
        radius = out.bolt_circle_diameter / 2
        for beta in out.bore_angles:
            centre = (radius * math.cos(beta), radius * math.sin(beta))
            msp.add_circle(centre, out.bore_diameter / 2, dxfattribs={"layer": "BORES"})
            zone_radii = [out.bore_diameter / 2 + bore_offset + clearance]
            if bore_offset != 0.0:
                zone_radii.append(out.bore_diameter / 2 + bore_offset)
            for r in zone_radii:
                msp.add_circle(centre, r, dxfattribs={"layer": "BORES_ZONE"})
            circles.append((centre, out.bore_diameter / 2, zone_radii))
    else:
        clearance = None
    mark = drive.pin_radius
    msp.add_point((0.0, 0.0), dxfattribs={"layer": "CENTRE"})
    msp.add_line((-mark, 0.0), (mark, 0.0), dxfattribs={"layer": "CENTRE"})
    msp.add_line((0.0, -mark), (0.0, mark), dxfattribs={"layer": "CENTRE"})
    atomic_write(target, lambda p: doc.saveas(p))
    svg = target.with_suffix(".svg")
    write_text(svg, _svg(drive, profile, limits, circles, title, grade))
    return {"profile_points": len(profile), "zone_points": len(inner), "profile_zone_mm": zone,
            "bore_zone_mm": clearance, "centred": centred, "bore_offset_mm": bore_offset, "dxf": target,
            "svg": svg}  # fmt: skip


def _printable(text: str) -> str:
    """Text without the control characters XML does not allow."""
    return "".join(c if c in "\t\n" or ord(c) >= 32 else " " for c in text)


def _svg(drive: Drive, profile: np.ndarray, limits: list, circles: list, title: str, grade) -> str:
    """An SVG of the same drawing, y up, in millimetres."""
    extent = drive.pin_circle_radius + drive.eccentricity
    size = 2 * extent

    def path(points: np.ndarray) -> str:
        head = f"M{points[0, 0]:.6f},{-points[0, 1]:.6f}"
        return head + "".join(f"L{x:.6f},{-y:.6f}" for x, y in points[1:]) + "Z"

    parts = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{size:.3f}mm" height="{size:.3f}mm" '
        f'viewBox="{-extent:.3f} {-extent:.3f} {size:.3f} {size:.3f}">',
        f"<title>{escape(_printable(title))} — disc profile, {grade_name(grade)} zone</title>",
        f'<path d="{path(profile)}" fill="none" stroke="black" stroke-width="0.05"/>',
        *(f'<path d="{path(limit)}" fill="none" stroke="red" stroke-width="0.03"/>' for limit in limits),
    ]
    for (x, y), designed, zone_radii in circles:
        parts.append(
            f'<circle cx="{x:.6f}" cy="{-y:.6f}" r="{designed:.6f}" fill="none" stroke="black" stroke-width="0.05"/>'
        )
        for r in zone_radii:
            parts.append(
                f'<circle cx="{x:.6f}" cy="{-y:.6f}" r="{r:.6f}" fill="none" stroke="red" stroke-width="0.03"/>'
            )
    mark = drive.pin_radius
    parts.append(f'<path d="M{-mark},0H{mark}M0,{-mark}V{mark}" stroke="green" stroke-width="0.05"/>')
    parts.append("</svg>")
    return "\n".join(parts) + "\n"
