"""The output mechanism: the flange's range the bores allow (docs/model.md §5.2, §2.4).

Bore ``j`` on the disc holds output pin ``j`` of the flange within its reach ``e + Δd_j``:
an interval ``m_j ± h_j`` of the flange's turn in closed form (:func:`bore_limits`); a
:class:`Mechanism` carries each case's clearances, its as-built eccentricity and, where
bores or pins are off their places, their centres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .envelope import centre_distance
from .geometry import Drive
from .places import Placement, part_centres


def bore_geometry(drive: Drive) -> tuple[np.ndarray, float]:
    out = drive.output
    assert out is not None
    angles = out.bore_angles
    return out.bolt_circle_diameter / 2 * np.exp(1j * angles), out.bolt_circle_diameter / 2


def bore_limits(
    drive: Drive,
    input_angle: np.ndarray,
    disc_angle: np.ndarray,
    clearance: np.ndarray,
    side: int,
    eccentricity: np.ndarray | float | None = None,
    bores: np.ndarray | None = None,
    pins: np.ndarray | None = None,
    strict: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each bore's own limit of the output-flange rotation ``ψ`` [rad], ``(..., N_cs)``.

    Bore ``j`` allows ``|O2 + Rot(φ2) b_j − Rot(ψ) p_j| <= e + Δd_j`` (docs/model.md §5.2), an
    interval ``m_j ± h_j`` of ``ψ`` in closed form; ``side`` +1 gives its upper end, −1 its
    lower. ``clearance`` broadcasts against ``(..., N_cs)``; ``eccentricity``, the as-built
    ``|O2|`` (default ``e``), against ``input_angle`` (the reach ``e + Δd_j`` is the bore's
    and the pin's, of the designed ``e``); ``bores`` and ``pins``, the bores' centres ``b_j``
    on the disc and the pins' ``p_j`` on the flange (complex [mm], default both ``r_j`` on the
    bolt circle), against ``(..., N_cs)``. ``strict``: NaN for a bore that holds its pin at no
    flange angle (``||A_j| − |p_j|| > e + Δd_j``: parts off their places), else that bore's
    range closes to its middle. Also returns the bore centres ``A_j`` and the pins' ``p_j``
    (complex) [mm].
    """
    nominal, radius = bore_geometry(drive)
    distance = drive.eccentricity if eccentricity is None else np.asarray(eccentricity)
    centre = (distance * np.exp(1j * input_angle))[..., None]
    a = centre + np.exp(1j * disc_angle)[..., None] * (nominal if bores is None else bores)  # bore centres
    reach = drive.eccentricity + clearance
    if pins is None:
        pins, length = nominal, radius
    else:
        length = np.abs(pins)
    cos_half = (np.abs(a) ** 2 + length**2 - reach**2) / (2 * np.abs(a) * length)
    half = np.arccos(np.clip(cos_half, -1.0, 1.0))
    if strict:
        half = np.where(cos_half > 1.0 + 1e-12, np.nan, half)
    middle = np.angle(a * np.conj(pins))
    return middle + side * half, a, pins


@dataclass(frozen=True)
class Mechanism:
    """Each case's output mechanism as built: the bores' whole radial clearance ``(S, N_cs)``
    [mm], the disc centre's distance from the input axis ``(S,)`` [mm] and, where a bore or
    a pin is off its place, the bores' centres on the disc and the pins' on the flange
    (complex, ``(S, N_cs)`` [mm]; None: on the bolt circle as designed)."""

    clearance: np.ndarray
    eccentricity: np.ndarray
    bores: np.ndarray | None = None
    pins: np.ndarray | None = None
    moved: np.ndarray | None = None  # (S,) whether a case's bores or pins are off their places

    @classmethod
    def of(cls, drive: Drive, clearance: np.ndarray, delta: np.ndarray, placement: Placement | None) -> Mechanism:
        bores, pins = part_centres(drive, placement)
        moved = None if bores is None else placement.bores_displaced()
        return cls(clearance, centre_distance(drive, delta), bores, pins, moved)

    def displaced(self) -> np.ndarray:
        """Whether each case's bores or pins are off their places ``(S,)``."""
        return np.zeros(self.clearance.shape[0], bool) if self.moved is None else self.moved

    def __getitem__(self, index: object) -> Mechanism:
        moved = self.displaced()[index]
        if not np.any(moved):  # cases whose bores and pins are all in place: as designed
            return Mechanism(self.clearance[index], self.eccentricity[index])
        return Mechanism(self.clearance[index], self.eccentricity[index], self.bores[index], self.pins[index], moved)

    def limits(
        self, drive: Drive, input_angle: np.ndarray, disc_angle: np.ndarray, side: int, strict: bool = False
    ) -> np.ndarray:
        """:func:`bore_limits` of each case at angles ``(S,)`` or ``(S, A)``: ``(S[, A], N_cs)``."""
        if np.ndim(input_angle) == 2:

            def per(values):
                return None if values is None else values[:, None, :]

            return bore_limits(drive, input_angle, disc_angle, self.clearance[:, None, :], side,
                               self.eccentricity[:, None], per(self.bores), per(self.pins), strict)[0]  # fmt: skip
        return bore_limits(drive, input_angle, disc_angle, self.clearance, side, self.eccentricity, self.bores,
                           self.pins, strict)[0]  # fmt: skip


def output_range(
    drive: Drive, input_angle: np.ndarray, disc_angle: np.ndarray, mechanism: Mechanism | np.ndarray, side: int
) -> np.ndarray:
    """Extreme output-flange rotation ``ψ`` that every bore allows [rad]: the smallest upper
    limit of :func:`bore_limits` (``side`` +1), or the largest lower one (−1). Shapes:
    angles ``(S, A)``; the mechanism (:class:`Mechanism`, or the bores' clearance ``(S, N_cs)``
    of a drive as designed).
    """
    if not isinstance(mechanism, Mechanism):
        mechanism = Mechanism(mechanism, np.full(mechanism.shape[0], drive.eccentricity))
    limits = mechanism.limits(drive, input_angle, disc_angle, side)
    return limits.min(-1) if side > 0 else limits.max(-1)
