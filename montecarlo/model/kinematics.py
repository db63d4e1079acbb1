"""Exact kinematics of a cycloidal drive with profile and bore errors (docs/model.md §2–5).

Array convention, used throughout: cases (samples) first, then input angles, then
ring pins, ``(S, A, K)``. Per-tooth profile errors are ``(S, z1)`` in lobe order,
per-bore clearances ``(S, N_cs)`` in bore order (docs/model.md §1.3 layout).

How a contact is solved
-----------------------
With the eccentric at ``φ1`` the disc can only turn about its own centre ``O2``, so in
the disc frame ring pin ``k`` moves on a circle of radius ``ρ_k = |P_k − O2|``. The pin
touches the disc where that circle meets the actual pin-centre curve
``Γ(θ) = C(θ) − δ(θ) n(θ)`` (eq. 1 of the seed, docs/model.md §3.1–3.2): a one-dimensional root
``|Γ(θ)| = ρ_k`` on one flank, solved by safeguarded Newton inside the flank's bracket.
Each pin sits in the valley around its nearest root; the falling flank of the lobe
before it blocks the lag direction, the rising flank of the lobe after it the lead
direction. The disc rotation follows from the polar angles, its derivative along
``φ1`` in closed form by implicit differentiation, so the ratio ``i = dφ1/dφ2`` is
exact at every angle, including both one-sided values where the carrying pin changes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..numerics.roots import GOLDEN, golden_steps, rtsafe
from ..numerics.threads import in_slices
from . import contact
from .geometry import Drive
from .places import AssemblyError, Placement, as_cases, part_centres

ARCSEC_PER_RAD = 648000.0 / np.pi
ARCMIN_PER_RAD = 10800.0 / np.pi

_ANGLE_TOL = 1e-14  # [rad] input angle of switches, φ0 and Δφ
_SLICE_CONTACTS = 100_000  # contacts worth a thread of their own


class SolverError(RuntimeError):
    """A contact, switch or backlash solve that did not converge."""


ROOM = 1e-9  # [rad] a disc's or a flange's range may close by this much (round-off of contacts near a root)


# --------------------------------------------------------------------------- curves


def pin_centre_curve(drive: Drive, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nominal pin-centre curve ``C(θ) = R e^{iθ} − e e^{iNθ}`` and its derivatives.

    Parameters
    ----------
    drive : Drive
    theta : ndarray
        Curve parameter [rad].

    Returns
    -------
    c, dc, ddc : ndarray of complex
        ``C``, ``dC/dθ``, ``d²C/dθ²`` [mm] as complex numbers ``x + iy`` (docs/model.md §2.1).
    """
    r, e, n = drive.pin_circle_radius, drive.eccentricity, drive.ring_pins
    a = r * np.exp(1j * theta)
    b = e * np.exp(1j * n * theta)
    return a - b, 1j * (a - n * b), -(a - n * n * b)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.real(np.conj(a) * b)


def actual_curve(drive: Drive, theta: np.ndarray, profile_error: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Actual pin-centre curve ``Γ = C − δ n`` and ``dΓ/dθ`` for a piecewise-constant ``δ``.

    ``n`` is the outward unit normal of ``C``; ``δ ≥ 0`` removes material (docs/model.md §2.2).
    """
    c, dc, ddc = pin_centre_curve(drive, theta)
    speed = np.abs(dc)
    normal = -1j * dc / speed
    dnormal = -1j * (ddc / speed - dc * _dot(dc, ddc) / speed**3)
    return c - profile_error * normal, dc - profile_error * dnormal


# --------------------------------------------------------------------------- root finding


# --------------------------------------------------------------------------- contacts


@dataclass(frozen=True)
class _Contact:
    """Disc rotation from nominal at first contact, ``λ`` [rad], and ``dλ/dφ1`` [-]."""

    rotation: np.ndarray
    rate: np.ndarray


def nearest_valley(drive: Drive, input_angle: np.ndarray, pin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest lobe root of each pin's nominal contact: its index and ``θ_k − root`` [rad]."""
    theta_nominal = 2 * np.pi * pin / drive.ring_pins + input_angle / drive.z1
    valley = np.rint(theta_nominal * drive.z1 / (2 * np.pi))
    return valley.astype(np.int64), theta_nominal - 2 * np.pi * valley / drive.z1


def contact_lobe(drive: Drive, input_angle: np.ndarray, pin: np.ndarray, direction: int) -> np.ndarray:
    """Lobe whose flank ring pin ``pin`` touches when the disc turns in ``direction``.

    The pin sits in the valley around its nearest root; the falling flank of the lobe
    before that root blocks the lag direction (+1), the rising flank of the lobe after
    it the lead direction (−1) (docs/model.md §2.1 lobe numbering).
    """
    valley, _ = nearest_valley(drive, input_angle, pin)
    return (valley - 1) % drive.z1 if direction > 0 else valley % drive.z1


def pair_errors(drive: Drive, profile_error: np.ndarray, ring_error: np.ndarray | None = None) -> np.ndarray:
    """The normal offset ring pin ``k`` meets on lobe ``j``, ``δ_j + r_k`` ``(S, N, z1)`` [mm].

    A ring pin whose radius is ``r_k`` short of nominal touches a lobe exactly where the
    nominal pin touches that lobe offset inward by ``r_k`` more: the contact is the pin
    centre on the curve offset by the pin's radius (docs/model.md §2.3). ``profile_error``
    ``(S, z1)``, ``ring_error`` ``(S, N)`` or None. (The exact solver carries the two as
    one row per case, :func:`case_errors`.)
    """
    profile_error = np.asarray(profile_error, dtype=float)
    s, n = profile_error.shape[0], drive.ring_pins
    if ring_error is None:
        return np.broadcast_to(profile_error[:, None, :], (s, n, drive.z1))
    return profile_error[:, None, :] + np.asarray(ring_error, dtype=float)[:, :, None]


def case_errors(
    drive: Drive, profile_error: np.ndarray, ring_error: np.ndarray | None = None, placement: Placement | None = None
) -> np.ndarray:
    """A case's errors as the exact solver carries them, one row per case [mm]: each lobe's
    profile error, then how much each ring pin's radius falls short (0 for None), ``(S,
    z1 + N)``; pin ``k`` meets lobe ``j`` at their sum (:func:`pair_errors`). With a ring pin
    or the eccentric off its place (:class:`Placement`), ``(S, z1 + 3N + 1)``: then each
    pin's radial and tangential displacement and the eccentricity's error. A row already
    that wide is returned as it is."""
    profile_error = np.asarray(profile_error, dtype=float)
    z1, n = drive.z1, drive.ring_pins
    if profile_error.shape[-1] in (z1 + n, z1 + 3 * n + 1):
        if placement is not None or ring_error is not None:
            raise ValueError("case rows already carry the ring pins' errors and places")
        return profile_error
    s = profile_error.shape[0]
    ring = np.zeros((s, n)) if ring_error is None else ring_error
    parts = [profile_error, np.asarray(ring, dtype=float)]
    if placement is not None and placement.ring_moved:
        parts += [placement.pin_radial, placement.pin_tangential, placement.eccentricity_error[:, None]]
    return np.concatenate(parts, axis=1)


def carries_places(drive: Drive, errors: np.ndarray) -> bool:
    """Whether case rows (:func:`case_errors`) carry the pins' places and the eccentricity."""
    return errors.shape[-1] > drive.z1 + drive.ring_pins


def _displaced(drive: Drive, errors: np.ndarray) -> np.ndarray:
    """Which cases ``(S,)`` have a pin off its place or the eccentricity off."""
    if not carries_places(drive, errors):
        return np.zeros(errors.shape[0], bool)
    return np.any(errors[:, drive.z1 + drive.ring_pins :] != 0, axis=1)


def centre_distance(drive: Drive, errors: np.ndarray) -> np.ndarray:
    """The as-built eccentricity of each case ``(S,)`` [mm] (:func:`case_errors`)."""
    if not carries_places(drive, errors):
        return np.full(errors.shape[0], drive.eccentricity)
    return drive.eccentricity + errors[:, drive.z1 + 3 * drive.ring_pins]


def _offset_range(drive: Drive, errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least and the largest offset any pin meets on any lobe, per case ``(S,)``."""
    lobes, ring = errors[:, : drive.z1], errors[:, drive.z1 : drive.z1 + drive.ring_pins]
    return lobes.min(axis=1) + ring.min(axis=1), lobes.max(axis=1) + ring.max(axis=1)


def pin_contact(
    drive: Drive,
    input_angle: np.ndarray,
    pin: np.ndarray,
    profile_error: np.ndarray,
    case: np.ndarray,
    direction: int,
) -> _Contact:
    """First contact of ring pin ``pin`` when the disc turns from its nominal angle.

    Parameters
    ----------
    drive : Drive
    input_angle : ndarray
        Eccentric angle ``φ1`` [rad]; broadcast with ``pin`` and ``case``.
    pin : ndarray of int
        Ring-pin index ``k`` (pin at ``2πk/N``).
    profile_error : ndarray, shape (S, z1) or (S, z1 + N)
        Inward normal offset of each lobe ``δ_j`` [mm], and each ring pin's radius
        shortfall (:func:`case_errors`).
    case : ndarray of int
        Row of ``profile_error`` for each element.
    direction : {+1, -1}
        +1 turns the disc in the lag direction (``φ2 > −φ1/z1``), −1 in the lead.

    Returns
    -------
    _Contact
        ``rotation`` ``λ = φ2 + φ1/z1`` at contact [rad] (``±inf`` where the pin cannot
        touch, e.g. at a lobe tip), ``rate`` ``dλ/dφ1`` along that contact [-].

    Raises
    ------
    SolverError
        If a contact that exists does not converge.
    """
    input_angle, pin, case = np.broadcast_arrays(input_angle, pin, case)
    if carries_places(drive, profile_error):  # the lobe met follows the pin's own valley
        shape = input_angle.shape
        rotation, rate = np.empty(input_angle.size), np.empty(input_angle.size)
        contact.placed_flanks(
            float(drive.z1), float(drive.ring_pins), drive.pin_circle_radius, drive.eccentricity, int(direction),
            np.array(input_angle, dtype=float).ravel(), np.array(pin, dtype=np.int64).ravel(),
            np.array(case, dtype=np.int64).ravel(), np.require(profile_error, float, ["C"]), rotation, rate,
        )  # fmt: skip
        return _Contact(rotation.reshape(shape), rate.reshape(shape))
    lobe = contact_lobe(drive, input_angle, pin, direction)
    offset = profile_error[case, lobe]
    if profile_error.shape[1] > drive.z1:  # and the pin's own shortfall
        offset = offset + profile_error[case, drive.z1 + pin]
    return flank_contact(drive, input_angle, pin, offset, direction)


def flank_contact(
    drive: Drive, input_angle: np.ndarray, pin: np.ndarray, lobe_error: np.ndarray, direction: int
) -> _Contact:
    """:func:`pin_contact` with the profile error of the touched lobe given per element [mm],
    the pins at their designed places.

    Each element is one compiled contact solve (:func:`montecarlo.model.contact.flank`).
    """
    input_angle, pin, delta = np.broadcast_arrays(input_angle, pin, lobe_error)
    shape = delta.shape
    rotation, rate = np.empty(delta.size), np.empty(delta.size)
    contact.flanks(
        float(drive.z1), float(drive.ring_pins), drive.pin_circle_radius, drive.eccentricity, int(direction),
        np.require(input_angle, float, ["C", "W"]).ravel(), np.require(pin, np.int64, ["C", "W"]).ravel(),
        np.require(delta, float, ["C", "W"]).ravel(), rotation, rate,
    )  # fmt: skip
    return _Contact(rotation.reshape(shape), rate.reshape(shape))


@dataclass(frozen=True)
class _Envelope:
    rotation: np.ndarray  # (S, A) first contact over all pins [rad]
    rate: np.ndarray  # (S, A) its dλ/dφ1
    pin: np.ndarray  # (S, A) the carrying pin


def tooth_envelope(drive: Drive, input_angle: np.ndarray, profile_error: np.ndarray, direction: int) -> _Envelope:
    """First contact over all ring pins at each input angle.

    Parameters
    ----------
    input_angle : ndarray, shape (A,) or (S, A)
        ``φ1`` [rad].
    profile_error : ndarray, shape (S, z1) or (S, z1 + N)
        ``δ_j`` [mm], or with each ring pin's shortfall (:func:`case_errors`).
    direction : {+1, -1}
        Lag (driving, the smallest ``λ``) or lead (the largest, ``λ <= 0``).
    """
    profile_error = case_errors(drive, profile_error)
    s = profile_error.shape[0]
    angles = np.broadcast_to(np.asarray(input_angle, dtype=float), (s, np.shape(input_angle)[-1]))
    angles = np.require(angles, None, ["C", "W"])
    rotation = np.empty(angles.shape)
    rate = np.empty(angles.shape)
    carrier = np.empty(angles.shape, dtype=np.int64)
    arguments = (
        float(drive.z1), float(drive.ring_pins), drive.pin_circle_radius, drive.eccentricity, int(direction), angles,
        np.require(profile_error, float, ["C", "W"]), rotation, rate, carrier,
    )  # fmt: skip
    # A thread start costs more than a few thousand contacts: slices of at least so many cases.
    in_slices(lambda first, last: contact.envelope(*arguments, first, last), s, _SLICE_CONTACTS // angles.size + 1)
    if not np.all(np.isfinite(rotation)):
        raise SolverError("no ring pin touches the disc at some input angle: the profile error is too large")
    return _Envelope(rotation, rate, carrier)


# --------------------------------------------------------------------------- switches


@dataclass(frozen=True)
class _Switches:
    case: np.ndarray  # (E,)
    input_angle: np.ndarray  # (E,) [rad]
    rotation: np.ndarray  # (E,) λ at the switch [rad]
    rates: np.ndarray  # (E, 2) dλ/dφ1 of the outgoing and the incoming pin


def switch_gap(p_rotation: np.ndarray, q_rotation: np.ndarray, direction: int) -> np.ndarray:
    """Which of two pins carries: negative while ``p`` does, positive once ``q`` does.

    ``direction·(λ_p − λ_q)`` where both contacts exist. A contact that does not exist
    (NaN, past a lobe tip) cannot carry, so the other pin does: −1 or +1 there; NaN
    where neither exists.
    """
    with np.errstate(invalid="ignore"):
        gap = direction * (p_rotation - q_rotation)
    has_p, has_q = np.isfinite(p_rotation), np.isfinite(q_rotation)
    return np.where(has_p & ~has_q, -1.0, np.where(has_q & ~has_p, 1.0, gap))


def _locate_switches(
    drive: Drive, grid: np.ndarray, envelope: _Envelope, profile_error: np.ndarray, direction: int
) -> _Switches:
    """Input angles where the carrying pin changes, solved to ``_ANGLE_TOL``.

    Each grid interval whose end points have different carriers holds a crossing of
    their ``λ`` curves; it is solved by safeguarded Newton and then checked against
    every other pin. An interval where a third pin carries in between is subdivided.
    """
    grid = np.broadcast_to(grid, envelope.pin.shape)
    case, a = np.nonzero(envelope.pin[:, :-1] != envelope.pin[:, 1:])
    lo, hi = grid[case, a], grid[case, a + 1]
    out_pin, in_pin = envelope.pin[case, a], envelope.pin[case, a + 1]
    found: list[tuple[np.ndarray, ...]] = []
    for _ in range(12):
        if case.size == 0:
            break

        def fdf(phi: np.ndarray, i: np.ndarray, p=out_pin, q=in_pin, c=case) -> tuple[np.ndarray, np.ndarray]:
            cp = pin_contact(drive, phi, p[i], profile_error, c[i], direction)
            cq = pin_contact(drive, phi, q[i], profile_error, c[i], direction)
            with np.errstate(invalid="ignore"):  # a missing contact's NaN slope means bisection
                return switch_gap(cp.rotation, cq.rotation, direction), direction * (cp.rate - cq.rate)

        phi, converged = rtsafe(fdf, lo, hi, 0.5 * (lo + hi), _ANGLE_TOL)
        if not converged.all():
            raise SolverError("a carrying-pin switch did not converge")
        # Either side of the switch the outgoing and the incoming pin must carry. The
        # switch is a crossing of their λ curves, or a jump where the incoming pin's
        # contact appears at a lobe tip (a lobe with almost no error): then φ2 jumps,
        # and the two one-sided ratios are still those of the two pins.
        side = 8 * _ANGLE_TOL * np.maximum(1.0, np.abs(phi))
        left, right = np.maximum(phi - side, lo), np.minimum(phi + side, hi)
        cp = pin_contact(drive, left, out_pin, profile_error, case, direction)
        cq = pin_contact(drive, right, in_pin, profile_error, case, direction)
        # Within ~1e-13 rad of a lobe tip a contact's existence is round-off: where the
        # one-sided contact is missing that close, look a little further from the switch.
        for factor in (1e2, 1e4, 1e6):
            missing_p, missing_q = ~np.isfinite(cp.rotation), ~np.isfinite(cq.rotation)
            if not (missing_p.any() or missing_q.any()):
                break
            left = np.where(missing_p, np.maximum(phi - factor * side, lo), left)
            right = np.where(missing_q, np.minimum(phi + factor * side, hi), right)
            cp = pin_contact(drive, left, out_pin, profile_error, case, direction)
            cq = pin_contact(drive, right, in_pin, profile_error, case, direction)
        pins = np.arange(drive.ring_pins)[None, :]
        ok = np.ones(case.shape, bool)
        for where, carrier in ((left, cp), (right, cq)):
            everyone = pin_contact(drive, where[:, None], pins, profile_error, case[:, None], direction).rotation
            extreme = everyone.min(-1) if direction > 0 else everyone.max(-1)
            ok &= np.isfinite(carrier.rotation)
            # λ of a contact that has just appeared at a lobe tip is round-off to ~1e-12 rad
            # (the flank's radius is stationary there): a third pin must be lower by more.
            ok &= direction * (carrier.rotation - extreme) <= 1e-11 + 1e-9 * np.abs(carrier.rotation)
        peak = np.maximum(cp.rotation, cq.rotation) if direction > 0 else np.minimum(cp.rotation, cq.rotation)
        found.append((case[ok], phi[ok], peak[ok], np.stack([cp.rate[ok], cq.rate[ok]], -1)))
        if ok.all():
            break
        # A third pin carries inside the interval: split it and look again.
        bad = ~ok
        sub = np.linspace(lo[bad], hi[bad], 17, axis=-1)  # (B, 17)
        bad_case = case[bad]
        sub_env = tooth_envelope(drive, sub, profile_error[bad_case], direction)
        b, j = np.nonzero(sub_env.pin[:, :-1] != sub_env.pin[:, 1:])
        case = bad_case[b]
        lo, hi = sub[b, j], sub[b, j + 1]
        out_pin, in_pin = sub_env.pin[b, j], sub_env.pin[b, j + 1]
    else:
        raise SolverError("carrying-pin switches could not be separated")
    if not found:
        return _Switches(np.empty(0, np.int64), np.empty(0), np.empty(0), np.empty((0, 2)))
    return _Switches(*(np.concatenate(parts) for parts in zip(*found, strict=True)))


def _golden_max(func: Callable[[np.ndarray], np.ndarray], lo: np.ndarray, hi: np.ndarray, xtol: float) -> np.ndarray:
    """Largest value of ``func`` on ``[lo, hi]`` per case, by golden-section search.

    ``func`` maps angles ``(S, P)`` to values ``(S, P)``; the function must be unimodal
    in the bracket (a smooth peak or a kink of an envelope). Stops when the bracket is
    narrower than ``xtol`` [rad].
    """
    a, b = np.array(lo, dtype=float), np.array(hi, dtype=float)
    c, d = b - GOLDEN * (b - a), a + GOLDEN * (b - a)  # golden_points, on arrays
    values = func(np.stack([lo, hi, c, d], axis=-1))
    best = values.max(axis=1)
    fc, fd = values[:, 2].copy(), values[:, 3].copy()
    left = np.empty(a.shape, bool)
    while np.any(b - a > xtol):
        golden_steps(a, b, c, d, fc, fd, left)
        new = np.where(left, c, d)
        fnew = func(new[:, None])[:, 0]
        fc, fd = np.where(left, fnew, fc), np.where(left, fd, fnew)
        best = np.maximum(best, fnew)
    return best


# --------------------------------------------------------------------------- output mechanism


def _bore_geometry(drive: Drive) -> tuple[np.ndarray, float]:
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
    nominal, radius = _bore_geometry(drive)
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
class _Mechanism:
    """Each case's output mechanism as built: the bores' whole radial clearance ``(S, N_cs)``
    [mm], the disc centre's distance from the input axis ``(S,)`` [mm] and, where a bore or
    a pin is off its place, the bores' centres on the disc and the pins' on the flange
    (complex, ``(S, N_cs)`` [mm]; None: on the bolt circle as designed)."""

    clearance: np.ndarray
    eccentricity: np.ndarray
    bores: np.ndarray | None = None
    pins: np.ndarray | None = None

    @classmethod
    def of(cls, drive: Drive, clearance: np.ndarray, delta: np.ndarray, placement: Placement | None) -> _Mechanism:
        return cls(clearance, centre_distance(drive, delta), *part_centres(drive, placement))

    def __getitem__(self, index: object) -> _Mechanism:
        def take(values):
            return None if values is None else values[index]

        return _Mechanism(self.clearance[index], self.eccentricity[index], take(self.bores), take(self.pins))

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


def _output_range(
    drive: Drive, input_angle: np.ndarray, disc_angle: np.ndarray, mechanism: _Mechanism | np.ndarray, side: int
) -> np.ndarray:
    """Extreme output-flange rotation ``ψ`` that every bore allows [rad]: the smallest upper
    limit of :func:`bore_limits` (``side`` +1), or the largest lower one (−1). Shapes:
    angles ``(S, A)``; the mechanism (:class:`_Mechanism`, or the bores' clearance ``(S, N_cs)``
    of a drive as designed).
    """
    if not isinstance(mechanism, _Mechanism):
        mechanism = _Mechanism(mechanism, np.full(mechanism.shape[0], drive.eccentricity))
    limits = mechanism.limits(drive, input_angle, disc_angle, side)
    return limits.min(-1) if side > 0 else limits.max(-1)


# --------------------------------------------------------------------------- the solve


@dataclass(frozen=True)
class Solution:
    """Kinematic figures of each case (docs/model.md §3–5).

    Attributes
    ----------
    fluctuation_percent : ndarray (S,)
        ``100 · max |i/i0 − 1|`` over the cycle [%]; ``inf`` where the disc stops or
        turns back at some angle (after a jump of its angle at a lobe tip).
    te_pp_arcsec : ndarray (S,)
        Peak-to-peak transmission error ``φ2 + φ1/z1`` at the output [arcsec].
    phi0_rad, dphi_rad : ndarray (S,)
        The seed's backlash convention (Table 13): input rotation of phase A (disc
        still) and of phase B (to the first bore contact) [rad]; NaN without bores.
    lost_motion_arcmin : ndarray (S,)
        Total free play of the output, input held, both directions, the maximum over one
        input turn [arcmin]; NaN without bores.
    input_angle : ndarray (A,) or (S, A')
        Grid of the transmission curve, ``φ1`` [rad], over the cycle: one pitch for a
        uniform error, else one grid per case over the turn (with its tip events).
    ratio : ndarray (S, A)
        ``i/i0`` of the carrying pin on that grid [-].
    transmission_error : ndarray (S, A)
        ``φ2 + φ1/z1`` on that grid [rad].
    carrying_pin : ndarray (S, A)
        Index of the carrying ring pin.
    """

    fluctuation_percent: np.ndarray
    te_pp_arcsec: np.ndarray
    phi0_rad: np.ndarray
    dphi_rad: np.ndarray
    lost_motion_arcmin: np.ndarray
    input_angle: np.ndarray
    ratio: np.ndarray
    transmission_error: np.ndarray
    carrying_pin: np.ndarray


def max_profile_error(drive: Drive) -> float:
    """Largest profile error the solver accepts, half the eccentricity [mm].

    The contact search assumes every pin stays in the valley it sits in nominally; errors
    of the order of the lobe height break that (and no drive is made that badly).
    """
    return drive.eccentricity / 2


def ratio_deviation(rate: np.ndarray, z1: int) -> np.ndarray:
    """``i/i0 − 1`` from ``dλ/dφ1``: ``i/i0 = 1/(1 − z1 dλ/dφ1)`` with ``i0 = −z1`` [-]."""
    with np.errstate(divide="ignore"):
        return 1.0 / (1.0 - z1 * rate) - 1.0


def fluctuation_of(rate: np.ndarray, z1: int) -> np.ndarray:
    """``|i/i0 − 1|`` from ``dλ/dφ1`` [-]; ``inf`` where the disc stands still or turns back.

    With ``dλ/dφ1 >= 1/z1`` the disc's own rotation ``dφ2/dφ1 = dλ/dφ1 − 1/z1`` is not
    negative: the ratio has passed through its pole, so its fluctuation is unbounded.
    That happens right after the disc's angle jumps, where a thicker lobe's tip meets
    a pin (the incoming contact's rate is infinite there).
    """
    return np.where(z1 * rate >= 1.0, np.inf, np.abs(ratio_deviation(rate, z1)))


def solve(
    drive: Drive,
    profile_error: object,
    bore_error: object = None,
    *,
    ring_error: object = None,
    placement: Placement | None = None,
    angles_per_pitch: int = 48,
    turns: int = 1,
) -> Solution:
    """Solve the drive for each case.

    Parameters
    ----------
    drive : Drive
    profile_error : array_like, shape (), (S,) or (S, z1)
        Profile error of every lobe [mm]: a scalar or ``(S,)`` is uniform over the lobes.
    bore_error : array_like, shape (), (S,) or (S, N_cs), optional
        Radial clearance of each bore beyond nominal [mm], on top of the designed
        clearance of ``drive``; default 0. Ignored without an output mechanism. (An output
        pin thinner than nominal by ``2c`` adds ``c`` to its bore's clearance.)
    ring_error : array_like, shape (), (S,) or (S, N), optional
        How much each ring pin's radius falls short of nominal [mm] (half its diameter's
        shortfall): it adds to the offset of every lobe that pin meets (:func:`case_errors`).
    angles_per_pitch : int
        Grid points per ring-pin pitch of the input, ``2π/N``. Switches are solved
        exactly; the grid only has to separate them (see the resolution test).
    turns : int
        Input turns of the cycle for per-tooth errors (one is enough, docs/model.md §4).

    Returns
    -------
    Solution
        With parts off their places ``phi0_rad`` and ``dphi_rad`` are NaN: Table 13's
        convention starts from the designed zero.

    Raises
    ------
    AssemblyError
        Parts that stand into each other (docs/model.md §2.4).
    SolverError
        A contact, switch or backlash solve that did not converge.
    ValueError
        Errors of the wrong shape, not finite, or not small against the eccentricity.
    """
    z1, n = drive.z1, drive.ring_pins
    lobes = as_cases(profile_error, z1, "profile_error")
    s = lobes.shape[0]
    ring = None if ring_error is None else as_cases(ring_error, n, "ring_error", s, signed=True)
    if ring is not None and ring.shape[0] != s:
        raise ValueError(f"ring_error has {ring.shape[0]} cases, profile_error {s}")
    if placement is not None and placement.cases != s:
        raise ValueError(f"placement has {placement.cases} cases, profile_error {s}")
    delta = case_errors(drive, lobes, ring, placement)
    least, largest = _offset_range(drive, delta)
    if np.any(least < 0):
        raise ValueError("a ring pin oversize by more than its lobe's profile error stands into the disc")
    moved = np.abs(delta[:, z1 + n :]).max(axis=1, initial=0.0)
    if np.any(largest + moved >= max_profile_error(drive)):
        raise ValueError(
            "profile_error (with the pins' and the eccentric's displacements) must be below half the eccentricity: "
            "the model is a small-error model"
        )
    each = (lobes, ring) if placement is None else (lobes, ring, placement.pin_radial, placement.pin_tangential)
    uniform = all(value is None or bool(np.all(value == value[:, :1])) for value in each)
    pitch = 2 * np.pi / n
    if uniform:  # the ratio repeats every pitch (docs/model.md §4)
        grid = np.linspace(0.0, pitch, angles_per_pitch + 1)
    else:
        grid = np.linspace(0.0, turns * 2 * np.pi, turns * n * angles_per_pitch + 1)

    cycle_grid = grid if uniform else _with_tip_events(drive, grid, delta)
    lag = tooth_envelope(drive, cycle_grid, delta, +1)
    if _displaced(drive, delta).any():  # a pin or the disc moved into the other: the disc cannot turn
        _check_ring_room(drive, delta)
        room = lag.rotation - tooth_envelope(drive, cycle_grid, delta, -1).rotation
        if np.any(room.min(axis=1) < -ROOM):
            raise AssemblyError(
                "ring",
                "the ring pins' places and the eccentricity leave the disc no room: a pin stands into it "
                "(more profile modification, or smaller displacements)",
            )
    switches = _locate_switches(drive, cycle_grid, lag, delta, +1)
    deviation = fluctuation_of(lag.rate, z1).max(axis=1)
    if switches.case.size:
        at_switch = fluctuation_of(switches.rates, z1).max(axis=1)
        np.maximum.at(deviation, switches.case, at_switch)

    te_max = lag.rotation.max(axis=1)
    if switches.case.size:
        np.maximum.at(te_max, switches.case, switches.rotation)
    te_min = _refine_min_lag(drive, cycle_grid, lag, delta, periodic=uniform)

    phi0 = dphi = lost_motion = np.full(s, np.nan)
    if drive.output is not None:
        clearance = as_cases(
            0.0 if bore_error is None else bore_error, drive.output.output_pins, "bore_error", s, signed=True
        )
        if clearance.shape[0] != s:
            raise ValueError(f"bore_error has {clearance.shape[0]} cases, profile_error {s}")
        clearance = clearance + drive.designed_bore_clearance
        if np.any(clearance < 0):
            raise ValueError("a bore tighter than its pin's orbit (d_cs + 2e) cannot let the pin turn")
        mechanism = _Mechanism.of(drive, clearance, delta, placement)
        # Table 13's convention starts from the designed zero (disc and flange at 0); parts
        # off their places have none: NaN.
        moved = _displaced(drive, delta) | (mechanism.bores is not None)
        phi0 = np.full(s, np.nan)
        dphi = np.full(s, np.nan)
        if not moved.all():
            rest = np.flatnonzero(~moved)
            phi0[rest] = _phase_a(drive, delta[rest])
            dphi[rest] = _phase_b(drive, delta[rest], mechanism[rest], phi0[rest]) - phi0[rest]
        if uniform:
            lost_motion = _lost_motion_uniform(drive, delta, mechanism, lag, grid)
        else:
            turn = _with_tip_events(drive, np.linspace(0.0, 2 * np.pi, n * angles_per_pitch + 1), delta)
            turn_lag = lag if turns == 1 else tooth_envelope(drive, turn, delta, +1)
            lead = tooth_envelope(drive, turn, delta, -1)
            lost_motion = _lost_motion(drive, delta, mechanism, turn, turn_lag.rotation, lead.rotation, periodic=False)
        lost_motion = lost_motion * ARCMIN_PER_RAD

    return Solution(
        fluctuation_percent=100 * deviation,
        te_pp_arcsec=(te_max - te_min) * ARCSEC_PER_RAD,
        phi0_rad=phi0,
        dphi_rad=dphi,
        lost_motion_arcmin=lost_motion,
        input_angle=cycle_grid,
        ratio=1.0 + ratio_deviation(lag.rate, z1),
        transmission_error=lag.rotation,
        carrying_pin=lag.pin,
    )


def solve_or_nan(
    drive: Drive,
    profile_error: np.ndarray,
    bore_error: np.ndarray | None,
    names,
    ring_error=None,
    placement: Placement | None = None,
    **options,
) -> dict:
    """:func:`solve` of cases ``(S, z1)``, the figures ``names`` as arrays ``(S,)``, and
    ``solved`` ``(S,)``: a case the solver cannot solve (:class:`SolverError`) or whose parts
    stand into each other (:class:`AssemblyError`) gets NaN figures and ``solved`` False,
    and the other cases of the batch are not lost."""
    try:
        exact = solve(drive, profile_error, bore_error, ring_error=ring_error, placement=placement, **options)
        return {**{name: getattr(exact, name) for name in names}, "solved": np.ones(len(profile_error), bool)}
    except (SolverError, AssemblyError):
        if len(profile_error) == 1:
            return {**{name: np.full(1, np.nan) for name in names}, "solved": np.zeros(1, bool)}

    def one(values, i):
        return None if values is None else values[i : i + 1]

    cases = (
        (profile_error[i : i + 1], one(bore_error, i), names, one(ring_error, i), one(placement, i))
        for i in range(len(profile_error))
    )
    parts = [solve_or_nan(drive, *case, **options) for case in cases]
    return {name: np.concatenate([part[name] for part in parts]) for name in parts[0]}


def _at_angle(drive: Drive, phi: np.ndarray, delta: np.ndarray, direction: int) -> _Envelope:
    """Envelope at one angle per case, ``phi`` (S,)."""
    env = tooth_envelope(drive, phi[:, None], delta, direction)
    return _Envelope(env.rotation[:, 0], env.rate[:, 0], env.pin[:, 0])


def _refine_min_lag(drive: Drive, grid: np.ndarray, lag: _Envelope, delta: np.ndarray, periodic: bool) -> np.ndarray:
    """Smallest lag over the cycle: the grid minimum refined by golden section."""
    lo, hi = _bracket(np.broadcast_to(grid, lag.rotation.shape), lag.rotation.argmin(axis=1), periodic)
    # A smooth minimum: a bracket of 1e-7 rad leaves an error of order 1e-14 rad.
    return -_golden_max(lambda phi: -tooth_envelope(drive, phi, delta, +1).rotation, lo, hi, 1e-7)


def _check_ring_room(drive: Drive, delta: np.ndarray) -> None:
    """Refuse a pin that comes nearer the disc's centre than the valley roots: at its
    closest (the eccentric pointing at it) it sits at a root, which no flank's contact
    sees (the pin is below both flanks). Every pin meets every valley in a few turns."""
    z1, n = drive.z1, drive.ring_pins
    radial, tangential = delta[:, z1 + n : z1 + 2 * n], delta[:, z1 + 2 * n : z1 + 3 * n]
    closest = np.hypot(drive.pin_circle_radius + radial, tangential) - centre_distance(drive, delta)[:, None]
    root = drive.pin_circle_radius - drive.eccentricity - delta[:, :z1].min(axis=1)[:, None] - delta[:, z1 : z1 + n]
    if np.any(closest < root - 1e-12):
        raise AssemblyError(
            "ring",
            "a ring pin comes nearer the disc's centre than its valleys' roots: it stands into the disc "
            "(an eccentric longer, or a pin further in, than the profile modification allows)",
        )


def _phase_a(drive: Drive, delta: np.ndarray) -> np.ndarray:
    """``φ0``: input rotation with the disc held at ``φ2 = 0`` until a tooth touches [rad].

    Root of ``λ_lag(φ1) − φ1/z1`` (docs/model.md §5.1, phase A).
    """
    z1 = drive.z1

    def fdf(phi: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = _at_angle(drive, phi, delta[i], +1)
        return env.rotation - phi / z1, env.rate - 1.0 / z1

    lo = np.zeros(delta.shape[0])
    largest = _offset_range(drive, delta)[1]
    hi = _expand(fdf, lo, 2 * largest / drive.eccentricity + 1e-9, positive=False)
    phi0, converged = rtsafe(fdf, lo, hi, 0.5 * hi, _ANGLE_TOL)
    if not converged.all():
        raise SolverError("phase A (φ0) did not converge")
    # Without profile error a tooth touches at once (λ = 0 up to round-off).
    return np.where((largest == 0) & ~_displaced(drive, delta), 0.0, phi0)


def _phase_b(drive: Drive, delta: np.ndarray, mechanism: _Mechanism, phi0: np.ndarray) -> np.ndarray:
    """Input angle of the first driving-pin contact, output held, disc driven [rad].

    Root of ``max_j |O2 + Rot(φ2) b_j − p_j| − (e + Δd_j)`` (the seed's eq. 2; ``b_j`` the
    bore's centre on the disc, ``p_j`` the pin's on the flange). A bore that touches its pin
    already at ``φ0`` (no clearance, or one taken up by the parts' places) drives at once.
    """
    z1, e = drive.z1, drive.eccentricity
    nominal, radius = _bore_geometry(drive)
    built, clearance = mechanism.eccentricity, mechanism.clearance

    def fdf(phi: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = _at_angle(drive, phi, delta[i], +1)
        disc = env.rotation - phi / z1
        ddisc = env.rate - 1.0 / z1
        centre = (built[i] * np.exp(1j * phi))[:, None]
        if mechanism.bores is None:
            bores = nominal
            gap = centre + (np.exp(1j * disc)[:, None] - 1.0) * bores  # bore centre − pin centre
        else:
            bores = mechanism.bores[i]
            gap = centre + np.exp(1j * disc)[:, None] * bores - mechanism.pins[i]
        dgap = 1j * centre + 1j * np.exp(1j * disc)[:, None] * bores * ddisc[:, None]
        distance = np.abs(gap)
        g = distance - e - clearance[i]
        j = g.argmax(axis=1)[:, None]
        dg = _dot(gap, dgap) / distance
        return np.take_along_axis(g, j, 1)[:, 0], np.take_along_axis(dg, j, 1)[:, 0]

    everything = np.arange(phi0.size)
    at_once = (clearance.min(axis=1) == 0) & (built == e) & (mechanism.bores is None)
    if mechanism.bores is not None or np.any(built != e):
        at_once |= fdf(phi0, everything)[0] >= 0
    phi = phi0.copy()
    rest = np.flatnonzero(~at_once)
    if rest.size:
        lo = phi0[rest]
        step = 2 * clearance[rest].max(axis=1) * z1 / radius + 1e-9

        def part(x: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return fdf(x, rest[i])

        hi = _expand(part, lo, lo + step, positive=True)
        root, converged = rtsafe(part, lo, hi, 0.5 * (lo + hi), _ANGLE_TOL)
        if not converged.all():
            raise SolverError("phase B (Δφ) did not converge")
        phi[rest] = root
    return phi


def _expand(
    fdf: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], lo: np.ndarray, hi: np.ndarray, positive: bool
) -> np.ndarray:
    """Move ``hi`` away from ``lo`` until ``f(hi)`` has the wanted sign."""
    hi = hi.copy()
    everything = np.arange(hi.size)
    for _ in range(60):
        f, _ = fdf(hi, everything)
        short = f < 0 if positive else f > 0
        if not short.any():
            return hi
        hi = np.where(short, lo + 2 * (hi - lo), hi)
    raise SolverError("could not bracket the backlash root")


def _bracket(grid: np.ndarray, a: np.ndarray, periodic: bool) -> tuple[np.ndarray, np.ndarray]:
    """The grid neighbours around index ``a`` of each case's grid ``(S, A)``. Where the
    cycle is periodic (a uniform error: one pitch) the bracket reaches one spacing beyond
    either end of the grid; else (one turn of per-tooth errors, after which the disc has
    moved a tooth on) it stops at the ends: every figure is over that one turn."""
    rows = np.arange(grid.shape[0])
    last = grid.shape[1] - 1
    first_step = grid[:, 1] - grid[:, 0]
    last_step = grid[:, -1] - grid[:, -2]
    lo = np.where(a > 0, grid[rows, np.maximum(a - 1, 0)], grid[rows, 0] - last_step)
    hi = np.where(a < last, grid[rows, np.minimum(a + 1, last)], grid[rows, last] + first_step)
    if not periodic:
        lo, hi = np.maximum(lo, grid[:, 0]), np.minimum(hi, grid[:, last])
    return lo, hi


def _with_tip_events(drive: Drive, grid: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Each case's grid ``(S, A')``: ``grid`` plus points either side of every tip event.

    A pin passing a lobe tip loses its lead contact and gains its lag contact where
    its circle ``ρ_k(φ1)`` crosses the tip radius ``R + e − δ_j`` (docs/model.md §3.5); there
    its ``λ`` jumps. With a lobe of almost no error that new contact can carry at
    once, for less than a grid step; placing grid points either side of each event
    makes every such carrier visible to the switch search.
    """
    r, e, n, z1 = drive.pin_circle_radius, drive.eccentricity, drive.ring_pins, drive.z1
    start, stop = float(grid[0]), float(grid[-1])
    delta = case_errors(drive, delta)
    turns = np.arange(-1, int(np.ceil(stop / (2 * np.pi))) + 1)
    pin = np.arange(n).repeat(turns.size)  # (P,)
    laps = 2 * np.pi * np.tile(turns, n)
    if carries_places(drive, delta):  # each pin's own distance and angle from the ring's axis, (S, N)
        nominal = 2 * np.pi * np.arange(n) / n
        radial, tangential = delta[:, z1 + n : z1 + 2 * n], delta[:, z1 + 2 * n : z1 + 3 * n]
        distance, pin_angle = np.hypot(r + radial, tangential), nominal + np.arctan2(tangential, r + radial)
        centre = centre_distance(drive, delta)[:, None]
    else:
        distance, pin_angle, centre = np.full((1, n), r), 2 * np.pi * np.arange(n)[None, :] / n, e
    # The pin opposite the eccentric passes a tip at φ1 = α_k + π, once per turn.
    passes = pin_angle[:, pin] + np.pi + laps  # (S or 1, P)
    theta = 2 * np.pi * pin / n + (2 * np.pi * pin / n + np.pi + laps) / z1
    lobe = np.floor(theta * z1 / (2 * np.pi)).astype(np.int64) % z1
    tip_radius = r + e - (delta[:, lobe] + delta[:, z1 + pin])  # (S, P)
    rho = distance[:, pin]
    cosine = np.clip((rho * rho + centre * centre - tip_radius**2) / (2 * rho * centre), -1.0, 1.0)
    half_width = np.pi - np.arccos(cosine)  # ρ_k >= tip radius within ± this of the pass
    passes = np.broadcast_to(passes, half_width.shape)
    events = np.concatenate([passes - half_width, passes + half_width], axis=1)
    step = 1e-9  # [rad] either side of the event
    events = np.concatenate([events - step, events + step], axis=1)
    events = np.where((events > start) & (events < stop), events, start)  # outside: a repeat of the start
    merged = np.concatenate([np.broadcast_to(grid, (delta.shape[0], grid.size)), events], axis=1)
    return np.sort(merged, axis=1)


def _lost_motion_uniform(
    drive: Drive, delta: np.ndarray, mechanism: _Mechanism, lag_cycle: _Envelope, cycle_grid: np.ndarray
) -> np.ndarray:
    """Lost motion for a uniform profile error: λ repeats every pitch, so tile the cycle."""
    n = drive.ring_pins
    turn = np.linspace(0.0, 2 * np.pi, n * (cycle_grid.size - 1) + 1)
    lag = _tile(lag_cycle.rotation, n)
    lead = _tile(tooth_envelope(drive, cycle_grid, delta, -1).rotation, n)
    return _lost_motion(drive, delta, mechanism, np.broadcast_to(turn, lag.shape), lag, lead, periodic=True)


def _lost_motion(
    drive: Drive,
    delta: np.ndarray,
    mechanism: _Mechanism,
    turn: np.ndarray,
    lag: np.ndarray,
    lead: np.ndarray,
    periodic: bool,
) -> np.ndarray:
    """Lost motion at the output, the maximum over one input turn [rad].

    At each ``φ1`` the output can reach ``ψ_max`` with the disc at its lag limit and
    ``ψ_min`` with the disc at its lead limit; lost motion is ``ψ_max − ψ_min``: the
    tooth play plus the bore play (docs/model.md §5.2), without linearising their sum.
    ``turn`` is each case's grid over one turn ``(S, A)``, ``lag`` and ``lead`` the
    envelopes on it.
    """
    z1 = drive.z1
    nominal = -turn / z1
    moved = _displaced(drive, delta) | (mechanism.bores is not None)
    upper = mechanism.limits(drive, turn, nominal + lag, +1, moved.any())  # (S, A, N_cs)
    lower = mechanism.limits(drive, turn, nominal + lead, -1, moved.any())
    top, bottom = upper.min(-1), lower.max(-1)
    grid_play = top - bottom
    jammed = np.isnan(grid_play).any(axis=1) | (grid_play.min(axis=1) < -ROOM)
    if np.any(moved & jammed):  # no output angle fits every bore
        raise AssemblyError(
            "bores",
            "the eccentricity and the bores' and output pins' places leave the output pins no room in their bores "
            "at some input angle (displacements larger than the bores' clearance takes up)",
        )
    best = grid_play.max(axis=1)
    # Every grid maximum whose neighbourhood can hold more than the largest grid value:
    # between grid points a peak rises above its grid point by at most about the play's
    # change over one step. The narrowest peak may be the highest.
    # The turn is periodic: the last point is the first again.
    count = grid_play.shape[1]
    index = np.arange(count)
    left = grid_play[:, np.where(index > 0, index - 1, count - 2)]
    right = grid_play[:, np.where(index < count - 1, index + 1, 1)]
    rise = np.maximum(np.abs(grid_play - left), np.abs(right - grid_play))
    peak = (grid_play >= left) & (grid_play >= right) & (grid_play + rise >= best[:, None])
    case, a = np.nonzero(peak)
    lo, hi = _bracket(turn[case], a, periodic)

    def at(phi: np.ndarray, which: np.ndarray) -> np.ndarray:
        lag_at = tooth_envelope(drive, phi, delta[which], +1).rotation
        lead_at = tooth_envelope(drive, phi, delta[which], -1).rotation
        nominal = -phi / z1
        return _output_range(drive, phi, nominal + lag_at, mechanism[which], +1) - _output_range(
            drive, phi, nominal + lead_at, mechanism[which], -1
        )

    # The peak is often a kink of an envelope: 1e-9 rad there is ~1e-12 rad of play.
    refined = _golden_max(lambda phi: at(phi, case), lo, hi, 1e-9)
    np.maximum.at(best, case, refined)
    _kinks(drive, delta, mechanism, turn, lag, lead, upper, lower, best, at)
    return best


def _kinks(drive, delta, mechanism, turn, lag, lead, upper, lower, best, at) -> None:
    """Raise ``best`` to the play at every kink where the bore that binds changes and that
    can reach it: the least upper limit and the largest lower one have a kink there, whose
    sides can be as steep as a square root where a bore's range closes (§5.2), so that it
    can stand far above both grid points. Each bore's limit being monotone over a step, the
    kink lies below both bores' larger end values; it is the crossing of the two bores'
    limits, found by Illinois' false position (as the fast path's)."""
    z1 = drive.z1
    tops, bottoms = upper.argmin(-1), lower.argmax(-1)
    changes = (tops[:, 1:] != tops[:, :-1]) | (bottoms[:, 1:] != bottoms[:, :-1])
    changes &= turn[:, 1:] > turn[:, :-1]  # (a repeated angle is no step)
    c, a = np.nonzero(changes)
    if not c.size:
        return

    def bound(limits, ends, pick, other):  # the kink's bound from both binding bores' ends
        p, q = ends[c, a], ends[c, a + 1]
        first = pick(limits[c, a, p], limits[c, a + 1, p])
        second = pick(limits[c, a, q], limits[c, a + 1, q])
        return other(first, second)

    top_bound = bound(upper, tops, np.maximum, np.minimum)
    bottom_bound = bound(lower, bottoms, np.minimum, np.maximum)
    # A kink of an envelope within the step rises by about its change over the step.
    slack = np.abs(lag[c, a + 1] - lag[c, a]) + np.abs(lead[c, a + 1] - lead[c, a])
    keep = top_bound - bottom_bound + slack >= best[c]
    for side, limits, ends in ((+1, upper, tops), (-1, lower, bottoms)):
        chosen = keep & (ends[c, a] != ends[c, a + 1])
        if not chosen.any():
            continue
        k, i = c[chosen], a[chosen]
        p, q = ends[k, i], ends[k, i + 1]
        # f = side·(L_p − L_q): at most 0 where p binds, at least 0 where q does.
        lo, hi = turn[k, i].copy(), turn[k, i + 1].copy()
        f_lo = side * (limits[k, i, p] - limits[k, i, q])
        f_hi = side * (limits[k, i + 1, p] - limits[k, i + 1, q])
        sided = np.zeros(k.size, np.int64)
        point = np.where(f_lo >= 0, lo, hi)
        active = (f_lo < 0) & (f_hi > 0)
        for _ in range(60):
            j = np.flatnonzero(active)
            if not j.size:
                break
            with np.errstate(invalid="ignore", divide="ignore"):  # false position, or the middle
                xj = (lo[j] * f_hi[j] - hi[j] * f_lo[j]) / (f_hi[j] - f_lo[j])
            xj = np.where((lo[j] < xj) & (xj < hi[j]), xj, 0.5 * (lo[j] + hi[j]))
            envelope = tooth_envelope(drive, xj[:, None], delta[k[j]], side).rotation[:, 0]
            limit = mechanism[k[j]].limits(drive, xj, -xj / z1 + envelope, side)
            rows = np.arange(j.size)
            f = side * (limit[rows, p[j]] - limit[rows, q[j]])
            point[j] = xj
            above = f > 0  # Illinois: the end kept twice running has its value halved
            f_lo[j] = np.where(above, np.where(sided[j] == 1, 0.5 * f_lo[j], f_lo[j]), f)
            f_hi[j] = np.where(above, f, np.where(sided[j] == -1, 0.5 * f_hi[j], f_hi[j]))
            hi[j] = np.where(above, xj, hi[j])
            lo[j] = np.where(above, lo[j], xj)
            sided[j] = np.where(above, 1, -1)
            # Done where the limits agree to 1e-14 rad (the play's own round-off) or the bracket is closed.
            active[j] = (np.abs(f) > 1e-14) & np.isfinite(f) & (hi[j] - lo[j] > 1e-13 * (1.0 + np.abs(xj)))
        np.maximum.at(best, k, at(point[:, None], k)[:, 0])


def _tile(per_pitch: np.ndarray, pitches: int) -> np.ndarray:
    """Repeat values on ``[0, pitch]`` (end point included) over ``pitches`` pitches."""
    body = np.tile(per_pitch[:, :-1], (1, pitches))
    return np.concatenate([body, per_pitch[:, :1]], axis=1)
