"""Geometry of a single-stage cycloidal drive (docs/model.md §1).

Two ways to describe a drive are accepted:

* the module form of the seed paper: ``z1``, module ``m``, addendum-modification
  factor ``x`` and pin-radius factor ``rc*`` (:meth:`Drive.from_module`);
* the direct form of catalogues: ``z1``, pin-circle radius ``R``, eccentricity ``e``
  and pin radius ``rp`` (the :class:`Drive` constructor).

Nomenclature (paper symbol, name in code, unit):

=========  ========================  ======
``z1``     ``z1``                    [-]     lobes (teeth) of the disc
``N``      ``ring_pins``             [-]     ring pins, ``z1 + 1``
``R``      ``pin_circle_radius``     [mm]    radius of the ring-pin circle
``e``      ``eccentricity``          [mm]    eccentricity, centre distance ``a_w``
``rp``     ``pin_radius``            [mm]    ring-pin radius
``N_cs``   ``output_pins``           [-]     driving (output) pins
``d_cs``   ``output_pin_diameter``   [mm]
``D``      ``bolt_circle_diameter``  [mm]
``d_p``    ``bore_diameter``         [mm]    nominal ``d_cs + 2 e``
=========  ========================  ======

Every check raises :class:`GeometryError` naming the offending parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError


class GeometryError(InputError):
    """An impossible or invalid drive; ``field`` names the parameter at fault."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


def _positive_length(field: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise GeometryError(field, f"must be a number, got {value!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise GeometryError(field, f"must be a positive finite length, got {value!r}")
    return value


MAX_LOBES = 300  # the exact solver's work grows as z1²: z1 = 300 takes seconds a drive, 10^6 would take hours
MAX_COUNT = 1000  # output pins


def _count(field: str, value: object, minimum: int, maximum: int = MAX_COUNT) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer, float)):
        raise GeometryError(field, f"must be a whole number, got {value!r}")
    if isinstance(value, float) and (not math.isfinite(value) or value != int(value)):
        raise GeometryError(field, f"must be a whole number, got {value!r}")
    if int(value) < minimum:
        raise GeometryError(field, f"must be at least {minimum}, got {int(value)}")
    if int(value) > maximum:
        raise GeometryError(field, f"must be at most {maximum}, got {int(value)}")
    return int(value)


@dataclass(frozen=True)
class OutputMechanism:
    """Output pins in the disc's bores (docs/model.md §1.3).

    Parameters
    ----------
    output_pins : int
        Number of driving pins ``N_cs`` [-].
    output_pin_diameter : float
        Driving-pin diameter ``d_cs`` [mm].
    bolt_circle_diameter : float
        Bolt-circle diameter ``D`` of pins and bores [mm].
    bore_diameter : float
        Nominal bore diameter ``d_p`` [mm]; anything above ``d_cs + 2 e`` is a
        designed radial clearance of ``(d_p - d_cs)/2 - e``.
    """

    output_pins: int
    output_pin_diameter: float
    bolt_circle_diameter: float
    bore_diameter: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "output_pins", _count("output_pins", self.output_pins, 2))
        for name in ("output_pin_diameter", "bolt_circle_diameter", "bore_diameter"):
            object.__setattr__(self, name, _positive_length(name, getattr(self, name)))

    @property
    def bore_angles(self) -> np.ndarray:
        """Angular positions of bores and pins, ``π/N_cs + 2πj/N_cs`` [rad], shape (N_cs,)."""
        n = self.output_pins
        return np.pi / n + 2 * np.pi * np.arange(n) / n


@dataclass(frozen=True)
class Drive:
    """A cycloidal drive in direct form (docs/model.md §1).

    Parameters
    ----------
    z1 : int
        Number of disc lobes [-]; the ring has ``z1 + 1`` pins.
    pin_circle_radius : float
        Ring-pin circle radius ``R`` [mm].
    eccentricity : float
        Eccentricity ``e`` [mm].
    pin_radius : float
        Ring-pin radius ``rp`` [mm].
    output : OutputMechanism or None
        Output pins and bores; ``None`` when only the tooth contact is studied.
    module : float or None
        The module ``m`` [mm] when the drive was given in module form, else None.

    Raises
    ------
    GeometryError
        Non-positive or non-finite lengths, a looped or undercut profile, overlapping
        ring pins, bores that overlap each other or the disc edge, a bore smaller than
        its pin plus the eccentricity.
    """

    z1: int
    pin_circle_radius: float
    eccentricity: float
    pin_radius: float
    output: OutputMechanism | None = None
    module: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "z1", _count("z1", self.z1, 3, MAX_LOBES))
        for name in ("pin_circle_radius", "eccentricity", "pin_radius"):
            object.__setattr__(self, name, _positive_length(name, getattr(self, name)))
        self._validate()

    @classmethod
    def from_module(
        cls,
        z1: int,
        module: float,
        addendum_factor: float,
        pin_factor: float,
        output: OutputMechanism | None = None,
    ) -> Drive:
        """The seed paper's module form: ``R = m N/2``, ``e = (1 - x) m/2``, ``rp = rc* m``.

        Parameters
        ----------
        z1 : int
            Number of disc lobes [-].
        module : float
            Module ``m`` [mm].
        addendum_factor : float
            Addendum-modification factor ``x`` [-], strictly between 0 and 1.
        pin_factor : float
            Pin-radius factor ``rc*`` [-].
        output : OutputMechanism or None
            Output pins and bores.
        """
        z1 = _count("z1", z1, 3, MAX_LOBES)
        module = _positive_length("module_mm", module)
        try:
            x = float(addendum_factor)
        except (TypeError, ValueError):
            raise GeometryError("addendum_factor", f"must be a number, got {addendum_factor!r}") from None
        if not math.isfinite(x) or not 0 < x < 1:
            raise GeometryError(
                "addendum_factor",
                f"must lie strictly between 0 and 1 (e = (1 - x) m/2 > 0 and a loop-free profile), got {x!r}",
            )
        pin_factor = _positive_length("pin_factor", pin_factor)
        return cls(
            z1=z1,
            pin_circle_radius=module * (z1 + 1) / 2,
            eccentricity=(1 - x) * module / 2,
            pin_radius=pin_factor * module,
            output=output,
            module=module,
        )

    # Derived values of docs/model.md §1.1.
    @property
    def ring_pins(self) -> int:
        """Number of ring pins ``N = z1 + 1`` [-]."""
        return self.z1 + 1

    @property
    def shortening_coefficient(self) -> float:
        """``K1 = e N / R`` [-] (``1 - x`` in module form)."""
        return self.eccentricity * self.ring_pins / self.pin_circle_radius

    @property
    def working_pitch_radii(self) -> tuple[float, float]:
        """``(rw1, rw2) = (z1 e, N e)`` [mm]."""
        return self.z1 * self.eccentricity, self.ring_pins * self.eccentricity

    @property
    def lobe_height(self) -> float:
        """Total lobe height ``h = 2 e`` [mm]."""
        return 2 * self.eccentricity

    @property
    def pitch_diameter(self) -> float:
        """The size used for the profile tolerance, ``m z1`` [mm] (docs/model.md §6.1).

        For a drive given in direct form the module is taken as ``2 R / N``.
        """
        module = self.module if self.module is not None else 2 * self.pin_circle_radius / self.ring_pins
        return module * self.z1

    @property
    def designed_bore_clearance(self) -> float:
        """Radial bore clearance by design, ``(d_p - d_cs)/2 - e`` [mm]; 0 without bores."""
        if self.output is None:
            return 0.0
        return (self.output.bore_diameter - self.output.output_pin_diameter) / 2 - self.eccentricity

    def min_convex_curvature_radius(self) -> float:
        """Smallest radius of curvature of the pin-centre curve where it is convex [mm]."""
        theta = np.linspace(0.0, 2 * np.pi / self.z1, 4001)
        r, e, n = self.pin_circle_radius, self.eccentricity, self.ring_pins
        d1 = 1j * (r * np.exp(1j * theta) - n * e * np.exp(1j * n * theta))
        d2 = -(r * np.exp(1j * theta) - n * n * e * np.exp(1j * n * theta))
        curvature = np.imag(np.conj(d1) * d2) / np.abs(d1) ** 3
        return float(1.0 / curvature.max())

    def _validate(self) -> None:
        r, e, rp, n = self.pin_circle_radius, self.eccentricity, self.pin_radius, self.ring_pins
        if e * n >= r:
            raise GeometryError(
                "eccentricity",
                f"e·N = {e * n:.6g} mm must be below R = {r:.6g} mm (shortening coefficient "
                f"{e * n / r:.4g} >= 1 gives a looped pin-centre curve)",
            )
        rho = self.min_convex_curvature_radius()
        if rho <= rp:
            raise GeometryError(
                "pin_radius",
                f"profile undercut: the smallest radius of curvature of the lobes is {rho:.4g} mm, "
                f"not more than the pin radius {rp:.4g} mm",
            )
        pin_gap = 2 * r * math.sin(math.pi / n)
        if 2 * rp >= pin_gap:
            raise GeometryError(
                "pin_radius",
                f"neighbouring ring pins overlap: pin diameter {2 * rp:.4g} mm >= pin spacing {pin_gap:.4g} mm",
            )
        out = self.output
        if out is None:
            return
        if self.designed_bore_clearance < -1e-12:
            raise GeometryError(
                "bore_diameter",
                f"{out.bore_diameter:.6g} mm is smaller than output_pin_diameter + 2·eccentricity = "
                f"{out.output_pin_diameter + 2 * e:.6g} mm",
            )
        bolt_radius = out.bolt_circle_diameter / 2
        bore_gap = out.bolt_circle_diameter * math.sin(math.pi / out.output_pins)
        if out.output_pins > 1 and out.bore_diameter >= bore_gap:
            raise GeometryError(
                "bore_diameter",
                f"neighbouring bores overlap: diameter {out.bore_diameter:.4g} mm >= bore spacing {bore_gap:.4g} mm",
            )
        root_radius = r - e - rp
        if bolt_radius + out.bore_diameter / 2 >= root_radius:
            raise GeometryError(
                "bolt_circle_diameter",
                f"the bores reach the disc edge: D/2 + d_p/2 = {bolt_radius + out.bore_diameter / 2:.4g} mm "
                f">= root radius R - e - rp = {root_radius:.4g} mm",
            )
        if bolt_radius - out.bore_diameter / 2 <= 0:
            raise GeometryError(
                "bolt_circle_diameter",
                f"the bores reach the disc centre: D/2 = {bolt_radius:.4g} mm "
                f"<= d_p/2 = {out.bore_diameter / 2:.4g} mm",
            )
