"""The catalogue's reading of one drive under load (docs/model.md §8.4): its twist curve at
the input angle of its largest lost motion, and the load on each ring pin where the
largest pin force occurs, by the loaded reference (:mod:`montecarlo.model.loaded`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..model.envelope import pair_errors
from ..model.kinematics import ARCMIN_PER_RAD
from ..model.loaded import solve_loaded
from ..model.loaded import twist as loaded_twist
from ..model.places import Placement

CURVE_POINTS = 24  # torques on each side of the twist curve, from the test torque's tenth to the rated


def catalogue_view(
    study,
    profile_error: Sequence[float],
    bore_error: Sequence[float],
    sample: int,
    cell: dict,
    ring_error=None,
    placement: Placement | None = None,
) -> dict:
    """One drive's twist curve and pin loads, as plain numbers for ``summary.json``.

    The twist curve is the output angle against the output torque, input held, from
    ``−T_r`` to ``+T_r`` (the hysteresis loop of a catalogue without its friction), at
    the input angle where this drive's loaded lost motion is largest, with the
    catalogue's readings: lost motion between ``±T_test``, stiffness between ``T_r/2`` and
    ``T_r``. The pin loads are the ring-pin forces at ``T_r`` at the input angle of the
    largest one. ``bore_error`` holds each bore's clearance error with its output pin's
    shortfall, ``ring_error`` the ring pins' shortfalls (or None) [mm], ``placement`` its parts'
    places (one case; None: in place).
    """
    drive, load = study.drive, study.load
    lobes = np.asarray(profile_error, dtype=float)
    ring = None if ring_error is None else np.asarray(ring_error, dtype=float)[None, :]
    delta = pair_errors(drive, lobes[None, :], ring)[0]  # the offset each pin meets on each lobe
    errors = np.asarray(bore_error, dtype=float)[None, :] if drive.output is not None else None
    clearance = errors[0] + drive.designed_bore_clearance if errors is not None else None
    figures = solve_loaded(drive, lobes[None, :], errors, load, ring_error=ring, placement=placement)

    def twist(angles, torque):
        return loaded_twist(drive, load, angles, delta, clearance, torque, placement)

    per_pitch = 4
    angles = np.arange(drive.ring_pins * per_pitch) * (2 * np.pi / (drive.ring_pins * per_pitch))
    test, rated = load.test_torque, load.rated_torque_nm
    plus, _ = twist(angles, test)
    minus, _ = twist(angles, -test)
    at = int(np.argmax(plus - minus))
    phi = angles[at : at + 1]
    torques = np.geomspace(test / 10, rated, CURVE_POINTS)
    positive = np.array([twist(phi, t)[0][0] for t in torques])
    negative = np.array([twist(phi, -t)[0][0] for t in torques])
    middle = 0.5 * (plus[at] + minus[at])  # the curve's zero: the middle of the play at ±T_test
    full, forces = twist(angles, rated)
    worst = int(np.unravel_index(np.argmax(forces), forces.shape)[0])
    half, _ = twist(phi, rated / 2)
    at_rated, _ = twist(phi, rated)
    pins = np.arange(drive.ring_pins)
    return {
        "profile_grade": cell["profile_grade"],
        "bore_grade": cell["bore_grade"],
        "sample": int(sample),
        "input_angle_deg": float(np.degrees(phi[0])),
        "torque_nm": [*(-torques[::-1]).tolist(), *torques.tolist()],
        "twist_arcmin": [
            *((negative[::-1] - middle) * ARCMIN_PER_RAD).tolist(),
            *((positive - middle) * ARCMIN_PER_RAD).tolist(),
        ],
        "test_torque_nm": test,
        "rated_torque_nm": rated,
        "lost_motion_here_arcmin": float((plus[at] - minus[at]) * ARCMIN_PER_RAD),
        "twist_at_test_arcmin": [
            float((minus[at] - middle) * ARCMIN_PER_RAD),
            float((plus[at] - middle) * ARCMIN_PER_RAD),
        ],
        "twist_at_half_and_rated_arcmin": [
            float((half[0] - middle) * ARCMIN_PER_RAD),
            float((at_rated[0] - middle) * ARCMIN_PER_RAD),
        ],
        "stiffness_here_nm_per_arcmin": float((rated / 2) / ((at_rated[0] - half[0]) * ARCMIN_PER_RAD)),
        "figures": {name: float(values[0]) for name, values in figures.items()},
        "pin_loads": {
            "input_angle_deg": float(np.degrees(angles[worst])),
            "pin_angle_deg": (360.0 * pins / drive.ring_pins).tolist(),
            "force_n": forces[worst].tolist(),
            "carrying": int(np.count_nonzero(forces[worst] > 0)),
        },
        "output_at_rated_arcmin": float((full[worst] + angles[worst] / drive.z1) * ARCMIN_PER_RAD),
    }
