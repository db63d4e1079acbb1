"""The exact contacts of a cycloidal drive and their envelopes (docs/model.md §2–3).

Array convention, used throughout: cases (samples) first, then input angles, then
ring pins, ``(S, A, K)``. Per-tooth profile errors are ``(S, z1)`` in lobe order.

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

A case's errors travel as one row (:func:`case_errors`): each lobe's profile error, each
ring pin's radius shortfall and, where parts are off their places (docs/model.md §2.4), each
pin's displacement and the eccentricity's error. :func:`tooth_envelope` gives the first
contact over all pins at every input angle, :func:`locate_switches` the angles where the
carrying pin changes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..numerics.roots import rtsafe
from ..numerics.threads import in_slices
from . import contact
from .geometry import Drive
from .places import AssemblyError, Placement

ANGLE_TOL = 1e-14  # [rad] input angle of switches, φ0 and Δφ
_SLICE_CONTACTS = 100_000  # contacts worth a thread of their own


class SolverError(RuntimeError):
    """A contact, switch or backlash solve that did not converge."""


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


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.real(np.conj(a) * b)


def actual_curve(drive: Drive, theta: np.ndarray, profile_error: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Actual pin-centre curve ``Γ = C − δ n`` and ``dΓ/dθ`` for a piecewise-constant ``δ``.

    ``n`` is the outward unit normal of ``C``; ``δ ≥ 0`` removes material (docs/model.md §2.2).
    """
    c, dc, ddc = pin_centre_curve(drive, theta)
    speed = np.abs(dc)
    normal = -1j * dc / speed
    dnormal = -1j * (ddc / speed - dc * dot(dc, ddc) / speed**3)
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


def displaced(drive: Drive, errors: np.ndarray) -> np.ndarray:
    """Which cases ``(S,)`` have a pin off its place or the eccentricity off."""
    if not carries_places(drive, errors):
        return np.zeros(errors.shape[0], bool)
    return np.any(errors[:, drive.z1 + drive.ring_pins :] != 0, axis=1)


def centre_distance(drive: Drive, errors: np.ndarray) -> np.ndarray:
    """The as-built eccentricity of each case ``(S,)`` [mm] (:func:`case_errors`)."""
    if not carries_places(drive, errors):
        return np.full(errors.shape[0], drive.eccentricity)
    return drive.eccentricity + errors[:, drive.z1 + 3 * drive.ring_pins]


def offset_range(drive: Drive, errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
class Envelope:
    rotation: np.ndarray  # (S, A) first contact over all pins [rad]
    rate: np.ndarray  # (S, A) its dλ/dφ1
    pin: np.ndarray  # (S, A) the carrying pin


def tooth_envelope(drive: Drive, input_angle: np.ndarray, profile_error: np.ndarray, direction: int) -> Envelope:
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
    return Envelope(rotation, rate, carrier)


# --------------------------------------------------------------------------- switches


@dataclass(frozen=True)
class Switches:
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


def locate_switches(
    drive: Drive, grid: np.ndarray, envelope: Envelope, profile_error: np.ndarray, direction: int
) -> Switches:
    """Input angles where the carrying pin changes, solved to ``ANGLE_TOL``.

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

        phi, converged = rtsafe(fdf, lo, hi, 0.5 * (lo + hi), ANGLE_TOL)
        if not converged.all():
            raise SolverError("a carrying-pin switch did not converge")
        # Either side of the switch the outgoing and the incoming pin must carry. The
        # switch is a crossing of their λ curves, or a jump where the incoming pin's
        # contact appears at a lobe tip (a lobe with almost no error): then φ2 jumps,
        # and the two one-sided ratios are still those of the two pins.
        side = 8 * ANGLE_TOL * np.maximum(1.0, np.abs(phi))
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
        return Switches(np.empty(0, np.int64), np.empty(0), np.empty(0), np.empty((0, 2)))
    return Switches(*(np.concatenate(parts) for parts in zip(*found, strict=True)))


def check_ring_room(drive: Drive, delta: np.ndarray) -> None:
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
