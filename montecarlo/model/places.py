"""Parts off their designed places (docs/model.md §2.4): ring pins, the eccentric, bores and
output pins, each case's displacements as the solvers take them.

The disc's profile is always the designed one; what sits elsewhere is the parts it meets. A
:class:`Placement` holds, per case, each ring pin's radial and tangential displacement, the
eccentricity's error, each bore's place on the disc and each output pin's on the flange
[mm]; :func:`part_centres` turns the latter into centres. Parts that stand into each other
are refused with :class:`AssemblyError`, which says which side ran out of room.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Drive

ROOM = 1e-9  # [rad] a disc's or a flange's range may close by this much (round-off of contacts near a root)


class AssemblyError(ValueError):
    """Parts off their places (:class:`Placement`) that stand into each other: a ring pin
    into the disc (``parts`` "ring") or an output pin into its bore's wall at every output
    angle (``parts`` "bores"). The drive cannot be assembled or turned."""

    def __init__(self, parts: str, message: str):
        super().__init__(message)
        self.parts = parts


def as_cases(value: object, per_case: int, name: str, cases: int | None = None, signed: bool = False) -> np.ndarray:
    array = np.asarray(value, dtype=float)
    if array.ndim == 0:
        array = np.full((cases or 1, per_case), float(array))
    elif array.ndim == 1:
        array = np.repeat(array[:, None], per_case, axis=1)
    if array.ndim != 2 or array.shape[1] != per_case:
        raise ValueError(f"{name} must have shape (S,) or (S, {per_case}), got {np.shape(value)}")
    if not np.all(np.isfinite(array)) or (not signed and np.any(array < 0)):
        raise ValueError(f"{name} must be finite{'' if signed else ' and non-negative'} [mm]")
    return array


@dataclass(frozen=True)
class Placement:
    """How far each case's features sit from their designed places [mm] (docs/model.md §2.4):
    the ring pins' centres out from the pin circle and on along it (counter-clockwise),
    ``(S, N)``; the eccentricity's error (the disc centre's distance from the input axis less
    ``e``), ``(S,)``; the bores' centres on the disc and the output pins' on the flange, out
    from the bolt circle and on along it, ``(S, N_cs)``. The disc's profile is the designed
    one, of ``R`` and ``e``; so is the reach ``e + Δd_j`` of a bore with its pin."""

    pin_radial: np.ndarray
    pin_tangential: np.ndarray
    eccentricity_error: np.ndarray
    bore_radial: np.ndarray
    bore_tangential: np.ndarray
    output_pin_radial: np.ndarray
    output_pin_tangential: np.ndarray

    @classmethod
    def of(cls, drive: Drive, cases: int, **values: object) -> Placement | None:
        """Each of :data:`PLACES` given as a scalar, ``(S,)`` or ``(S, count)`` (the eccentricity's
        error a scalar or ``(S,)``), the rest 0; None where everything is in place. A ``ValueError``
        names a value of the wrong shape or not finite."""
        unknown = set(values) - set(PLACES)
        if unknown:
            raise ValueError(f"unknown placement {sorted(unknown)}")
        bores = drive.output.output_pins if drive.output is not None else 0
        arrays = {}
        for name in PLACES:
            value = values.get(name)
            if name == "eccentricity_error":
                array = np.broadcast_to(np.asarray(0.0 if value is None else value, dtype=float), (cases,)).copy()
                if not np.all(np.isfinite(array)):
                    raise ValueError("eccentricity_error must be finite [mm]")
            elif name.startswith("pin_"):
                array = as_cases(0.0 if value is None else value, drive.ring_pins, name, cases, signed=True)
            else:
                if value is not None and bores == 0:
                    raise ValueError(f"{name} needs an output mechanism")
                array = as_cases(0.0 if value is None else value, bores, name, cases, signed=True)
            if array.shape[0] != cases:
                raise ValueError(f"{name} has {array.shape[0]} cases, profile_error {cases}")
            arrays[name] = array
        if not any(np.any(array != 0) for array in arrays.values()):
            return None
        return cls(**arrays)

    def __post_init__(self) -> None:
        cases = self.eccentricity_error.shape[0]
        if self.eccentricity_error.ndim != 1 or any(getattr(self, name).shape[0] != cases for name in PLACES):
            raise ValueError(f"every place needs one row per case ({cases})")

    def __getitem__(self, index: object) -> Placement:
        return Placement(**{name: getattr(self, name)[index] for name in PLACES})

    @property
    def cases(self) -> int:
        return self.eccentricity_error.shape[0]

    @property
    def ring_moved(self) -> bool:
        """Whether a ring pin or the eccentric is off its place."""
        return bool(np.any(self.pin_radial) or np.any(self.pin_tangential) or np.any(self.eccentricity_error))

    def bores_displaced(self) -> np.ndarray:
        """Whether each case's bores or output pins are off their places ``(S,)``."""
        parts = (self.bore_radial, self.bore_tangential, self.output_pin_radial, self.output_pin_tangential)
        return np.any(np.concatenate(parts, axis=1) != 0, axis=1)

    @property
    def bores_moved(self) -> bool:
        """Whether a bore or an output pin is off its place."""
        return bool(self.bores_displaced().any())


PLACES = ("pin_radial", "pin_tangential", "eccentricity_error", "bore_radial", "bore_tangential", "output_pin_radial",
          "output_pin_tangential")  # fmt: skip


def part_centres(drive: Drive, placement: Placement | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The bores' centres on the disc and the output pins' on the flange, complex ``(S, N_cs)``
    [mm] (:class:`Placement`); None for both where every bore and pin is in place."""
    if placement is None or not placement.bores_moved:
        return None, None
    radius = drive.output.bolt_circle_diameter / 2
    turn = np.exp(1j * drive.output.bore_angles)
    bores = (radius + placement.bore_radial + 1j * placement.bore_tangential) * turn
    pins = (radius + placement.output_pin_radial + 1j * placement.output_pin_tangential) * turn
    return bores, pins
