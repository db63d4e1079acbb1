"""The drive under load, quasi-static (docs/model.md §8): the reference implementation.

Rigid disc, eccentric and output flange; elastic ring-pin–lobe and output-pin–bore
contacts, each a line contact of the disc's face width ``b``. At an input angle ``φ1``,
input held, an output torque ``T`` turns the disc beyond its first tooth contact until
the ring pins carry ``T`` about the disc centre, and the flange beyond its first bore
contact until the bores carry it about the output axis; the output's twist is the sum.

- **Gaps.** From the exact rigid contacts (:func:`montecarlo.model.contact.flank`): ring
  pin ``k`` touches after the disc has turned by ``g_k = λ_k − λ_first`` (lag direction,
  ``T > 0``; lead for ``T < 0``); bore ``j`` after the flange has turned by its own
  contact angle minus the first one's (the bores' closed form, docs/model.md §5.2).
- **Lever arms.** The contact normal runs through the pin centre; its arm about the disc
  centre is ``a_k = |Γ·Γ'|/|Γ'|`` at the contact's point of the pin-centre curve ``Γ``
  (so that ``dλ/dδ = 1/a_k``); a bore's is ``d|A_j − P_j|/dψ`` at its contact.
- **Contact law.** ``hertz`` (default): the approach of two elastic cylinders in line
  contact (docs/model.md §8.2, after Johnson [13] and Puttock & Thwaite [14]),
  ``w = (F/πb)·Σ_i c_i·(2 ln(4R_i/a) − 1)``, ``c_i = (1 − ν²)/E``, half-width
  ``a = sqrt(4FR/(πbE*))``, ``1/R = 1/R_1 + 1/R_2`` from the pin's and the profile's
  (or the bore's) radii of curvature at the contact. Written ``w = F·(A − B ln F)``, its
  inverse is the lower branch of Lambert's W. For steel it lies within 15 % of
  Palmgren's empirical ``w = 3.84·10⁻⁵ F^0.9/b^0.8`` (a test checks). ``linear``:
  ``F = k·w`` (for checks against closed forms).
- **Balance.** ``Σ_k F_k(a_k(ψ − g_k)) a_k = T`` for the disc, the same over the bores for
  the flange: each a monotone root in its angle, solved by safeguarded Newton
  (:func:`montecarlo.numerics.roots.rtsafe`).

The catalogue figures follow (:func:`solve_loaded`): lost motion between ``±T_test``,
torsional stiffness between ``T_r/2`` and ``T_r``, transmission error at ``T_r``, the
largest pin force and the pins in contact, each over one input turn. This module is the
slow, independent reference the loaded fast path is checked against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.special import lambertw

from ..errors import InputError
from ..numerics.roots import rtsafe
from . import contact
from .envelope import case_errors, check_ring_room, pair_errors
from .geometry import Drive
from .kinematics import ARCMIN_PER_RAD, ARCSEC_PER_RAD
from .mechanism import bore_limits
from .places import ROOM, AssemblyError, Placement, part_centres

LAWS = ("hertz", "linear")
_NEVER = 1e3  # [rad] the gap of a contact that cannot close
TEST_SHARE = 0.03  # the catalogues' test torque, 3 % of the rated torque
CARRYING = 1e-9  # a pin carries above this share of the largest force (below: round-off of a contact just closing)
STEEL_E_MPA, STEEL_POISSON = 210_000.0, 0.3
FIGURES = (
    "loaded_lost_motion_arcmin",
    "torsional_stiffness_nm_per_arcmin",
    "loaded_te_pp_arcsec",
    "max_pin_force_n",
    "pins_in_contact_min",
    "pins_in_contact_max",
)
"""The loaded figures of a sample, as ``montecarlo evaluate`` and a run name them."""


RANGES = {
    "rated_torque_nm": (1e-3, 1e7, "N·m"),
    "face_width_mm": (0.1, 1000.0, "mm"),
    "youngs_modulus_mpa": (100.0, 1e7, "MPa"),
}
"""Plausible bounds of a load's numbers: outside them the contact formulas lose their meaning."""
STIFFNESS_RANGE = (1e3, 1e10, "N/mm")
"""Of the linear law's contact stiffness: a steel pin on a 10 mm face is some 10⁵–10⁶ N/mm. Below,
the contacts' deflections grow to the eccentricity's size (a lost motion of degrees on a small
drive) and the model's small turns lose their meaning; above, the elastic turn drowns in the
rigid angles' round-off (at 10¹⁴ the loaded lost motion read below the rigid one)."""


class LoadError(InputError):
    """A load the model cannot take; the message names the field."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message


def _in_range(name: str, value, low: float, high: float, unit: str) -> None:
    """Refuse ``value`` of field ``name`` unless a number (not a truth value) in ``[low, high]``."""
    if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise LoadError(name, f"must be a positive number, got {value!r}")
    if not low <= value <= high:
        raise LoadError(name, f"must lie between {low:g} and {high:g} {unit} (a drive's), got {value:g}")


@dataclass(frozen=True)
class Load:
    """What the loaded drive is asked to carry, and its contacts' material.

    Parameters
    ----------
    rated_torque_nm : float
        Rated output torque ``T_r`` [N·m].
    face_width_mm : float
        Contact length of every pin: the disc's thickness ``b`` [mm].
    test_torque_nm : float or None
        The lost-motion test torque ``T_test`` [N·m]; default 3 % of ``T_r``.
    contact_law : {"hertz", "linear"}
    contact_stiffness_n_per_mm : float or None
        ``k`` of the linear law [N/mm] (that law only).
    youngs_modulus_mpa, poisson_ratio : float
        Of pins, disc and bores alike (steel by default).
    """

    rated_torque_nm: float
    face_width_mm: float
    test_torque_nm: float | None = None
    contact_law: str = "hertz"
    contact_stiffness_n_per_mm: float | None = None
    youngs_modulus_mpa: float = STEEL_E_MPA
    poisson_ratio: float = STEEL_POISSON

    def __post_init__(self) -> None:
        for name, bounds in RANGES.items():
            _in_range(name, getattr(self, name), *bounds)
        if self.test_torque_nm is not None and not (
            math.isfinite(self.test_torque_nm) and 0 < self.test_torque_nm <= self.rated_torque_nm
        ):
            raise LoadError("test_torque_nm", f"must lie in (0, rated_torque_nm], got {self.test_torque_nm!r}")
        if self.contact_law not in LAWS:
            raise LoadError("contact_law", f"must be one of {', '.join(LAWS)}, got {self.contact_law!r}")
        if self.contact_law == "linear":
            if self.contact_stiffness_n_per_mm is None:
                raise LoadError("contact_stiffness_n_per_mm", "the linear law needs a positive stiffness")
            _in_range("contact_stiffness_n_per_mm", self.contact_stiffness_n_per_mm, *STIFFNESS_RANGE)
        elif self.contact_stiffness_n_per_mm is not None:
            raise LoadError("contact_stiffness_n_per_mm", "is for the linear law only (contact_law = linear)")
        if not 0.0 <= self.poisson_ratio < 0.5:
            raise LoadError("poisson_ratio", f"must lie in [0, 0.5), got {self.poisson_ratio!r}")

    @property
    def test_torque(self) -> float:
        """``T_test`` [N·m]."""
        return self.test_torque_nm if self.test_torque_nm is not None else TEST_SHARE * self.rated_torque_nm


# --------------------------------------------------------------------------- the contact law


def law_coefficients(load: Load, r1: np.ndarray, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``A, B`` of the ``hertz`` law ``w = F·(A − B ln F)`` [mm/N] for radii of curvature
    ``r1``, ``r2`` [mm] (signed: negative concave), both bodies of the load's material."""
    c = (1.0 - load.poisson_ratio**2) / load.youngs_modulus_mpa
    e_star = 1.0 / (2.0 * c)
    b = load.face_width_mm
    with np.errstate(divide="ignore"):
        relative = 1.0 / (1.0 / r1 + 1.0 / r2)
    size = 2 * np.log(4 * np.abs(r1)) - 1 + 2 * np.log(4 * np.abs(r2)) - 1
    a_coef = c / (np.pi * b) * (size - 2 * np.log(4 * relative / (np.pi * b * e_star)))
    return a_coef, np.full_like(a_coef, 2 * c / (np.pi * b))


def approach(load: Load, force: np.ndarray, r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Normal approach ``w`` [mm] of a contact carrying ``force`` [N]."""
    force = np.asarray(force, dtype=float)
    if load.contact_law == "linear":
        return force / load.contact_stiffness_n_per_mm
    a_coef, b_coef = law_coefficients(load, r1, r2)
    top = np.exp(a_coef / b_coef - 1.0)  # past this force the formula has no approach (see force)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(force > 0, force * (a_coef - b_coef * np.log(force)), 0.0)
    return np.where(force > top, np.inf, w)


def force(load: Load, w: np.ndarray, r1: np.ndarray, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Contact force [N] at approach ``w`` [mm] (0 where ``w <= 0``) and ``dF/dw`` [N/mm]."""
    w = np.asarray(w, dtype=float)
    if load.contact_law == "linear":
        k = load.contact_stiffness_n_per_mm
        return np.where(w > 0, k * w, 0.0), np.where(w > 0, k, 0.0)
    a_coef, b_coef = law_coefficients(load, r1, r2)
    # w(F) rises to its largest value B·F* at F* = exp(A/B − 1), where the contact's
    # half-width has outgrown its radii; past it, a steep straight line keeps a balance's
    # trial angles monotone (a balance that ends there is refused by :func:`_balance`).
    top = np.exp(a_coef / b_coef - 1.0)
    w_top = b_coef * top
    inside = (w > 0) & (w < w_top)
    z = -np.where(inside, w, 0.0) / b_coef * np.exp(-a_coef / b_coef)
    f = np.where(inside, np.exp(a_coef / b_coef + np.real(lambertw(np.maximum(z, -1 / np.e), -1))), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(inside, 1.0 / (a_coef - b_coef * np.log(f) - b_coef), 0.0)
    beyond = w >= w_top
    steep = 1e3 * top / w_top
    f = np.where(beyond, top + (w - w_top) * steep, f)
    slope = np.where(beyond, steep, slope)
    return f, slope


def overloaded(load: Load, w: np.ndarray, r1: np.ndarray, r2: np.ndarray) -> np.ndarray:
    """Where the approach ``w`` is past the line-contact formula's reach (within 1 % of it)."""
    if load.contact_law == "linear":
        return np.zeros(np.shape(w), bool)
    a_coef, b_coef = law_coefficients(load, r1, r2)
    return w >= 0.99 * b_coef * np.exp(a_coef / b_coef - 1.0)


# --------------------------------------------------------------------------- the contacts


@njit(cache=True)
def _ring_contacts(z1, n, r, e, rp, direction, angles, delta, radial, tangential, centre, rotation, arm, radius):
    """Every ring pin's first contact at every angle, ``(A, N)``: ``λ`` (``direction·∞``
    where it cannot touch), its lever arm about the disc centre [mm] and the profile's
    signed radius of curvature there [mm]; each pin ``radial`` out and ``tangential`` on
    from its place ``(N,)``, the disc's centre at ``centre`` from the input axis [mm]."""
    turn = contact.ring_turn(z1, r, tangential)
    for a in range(angles.size):
        phi = angles[a]
        for k in range(int(n)):
            (lam, _, exists, theta, _), lobe = contact.flank_at(
                z1, n, r, e, direction, phi, k, delta[k], 0.0, radial[k], tangential[k], centre, turn
            )  # delta[k]: the offsets pin k meets, its shortfall in
            if not exists or not math.isfinite(lam):
                rotation[a, k], arm[a, k], radius[a, k] = direction * np.inf, np.nan, np.nan
                continue
            rotation[a, k] = lam
            arm[a, k], radius[a, k] = contact_arm(n, r, e, rp, theta, delta[k, lobe])


@njit(cache=True)
def contact_arm(n, r, e, rp, theta, delta):
    """A ring pin's contact at curve parameter ``theta`` of a lobe offset ``delta``: the lever
    arm of its normal about the disc centre, ``|Γ·Γ'|/|Γ'|`` [mm], and the profile's signed
    radius of curvature there, ``1/κ − r_p`` [mm] (Γ moved in by the pin's radius)."""
    gx, gy, dx, dy = contact.curve(n, r, e, theta, delta)
    speed = math.sqrt(dx * dx + dy * dy)
    step = 1e-6
    _, _, ax, ay = contact.curve(n, r, e, theta + step, delta)
    _, _, bx, by = contact.curve(n, r, e, theta - step, delta)
    ddx, ddy = (ax - bx) / (2 * step), (ay - by) / (2 * step)
    kappa = (dx * ddy - dy * ddx) / speed**3  # of Γ, positive where convex
    return abs(gx * dx + gy * dy) / speed, (1.0 / kappa if kappa != 0.0 else np.inf) - rp


@dataclass(frozen=True)
class _Side:
    """One side's contacts at each angle ``(A, P)``: gaps beyond the first contact [rad]
    (∞: never), lever arms [mm], radii of the two bodies [mm]; and the first contact's
    rotation ``(A,)`` [rad]."""

    first: np.ndarray
    gap: np.ndarray
    arm: np.ndarray
    r1: np.ndarray
    r2: np.ndarray


def ring_contacts(
    drive: Drive,
    angles: np.ndarray,
    delta: np.ndarray,
    direction: int,
    place: tuple[np.ndarray, np.ndarray, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every ring pin's exact contact at every input angle, ``(A, N)`` each: its disc
    rotation ``λ`` (``direction·∞`` where it cannot touch), its lever arm about the disc
    centre [mm] (0 there) and the profile's radius of curvature at the contact [mm]
    (negative concave; bounded by the pin circle radius where the profile is nearly
    flat, its body's size then bounding the approach). ``delta`` is each lobe's profile
    error ``(z1,)`` or the offset each pin meets on each lobe ``(N, z1)`` [mm]
    (:func:`montecarlo.model.envelope.pair_errors`: a ring pin short of its radius
    touches as a nominal pin on a lobe offset that much more; its contact law takes the
    radii of that offset and the nominal pin, a few micrometres on millimetres of
    curvature being a part in 10³ of a logarithm's argument). ``place``: each pin's radial
    and tangential displacement ``(N,)`` and the eccentricity's error [mm]
    (:class:`montecarlo.model.places.Placement`; None: as designed)."""
    n = drive.ring_pins
    shape = (angles.size, n)
    delta = np.broadcast_to(np.asarray(delta, dtype=float), (n, drive.z1))
    radial, tangential, shift = (np.zeros(n), np.zeros(n), 0.0) if place is None else place
    rotation, arm, radius = np.empty(shape), np.empty(shape), np.empty(shape)
    _ring_contacts(
        float(drive.z1), float(n), drive.pin_circle_radius, drive.eccentricity, drive.pin_radius,
        int(direction), np.ascontiguousarray(angles, dtype=float), np.ascontiguousarray(delta, dtype=float),
        np.ascontiguousarray(radial, dtype=float), np.ascontiguousarray(tangential, dtype=float),
        drive.eccentricity + float(shift), rotation, arm, radius,
    )  # fmt: skip
    r = drive.pin_circle_radius
    return rotation, np.nan_to_num(arm, nan=0.0), np.clip(np.nan_to_num(radius, nan=r), -r, r)


def _ring_side(drive: Drive, angles: np.ndarray, delta: np.ndarray, direction: int, place=None) -> _Side:
    rotation, arm, profile = ring_contacts(drive, angles, delta, direction, place)
    first = rotation.min(axis=1) if direction > 0 else rotation.max(axis=1)
    gap = direction * (rotation - first[:, None])  # ≥ 0; ∞ where the pin cannot touch
    gap = np.where(np.isfinite(gap), gap, _NEVER)
    return _Side(first, gap, arm, np.full(rotation.shape, drive.pin_radius), profile)


def _bore_side(
    drive: Drive, angles: np.ndarray, disc: np.ndarray, clearance: np.ndarray, direction: int, places=(None,) * 3
) -> _Side:
    """The bores with the disc at ``disc`` ``(A,)`` [rad]: each bore's own contact angle of
    the flange (docs/model.md §5.2), its gap beyond the first, its lever arm; ``places``:
    the as-built eccentricity and the bores' and pins' centres (:func:`bore_limits`)."""
    out = drive.output
    strict = any(place is not None for place in places)
    own, a, bores = bore_limits(drive, angles, disc, clearance, direction, *places, strict)  # each bore's contact angle
    first = own.min(axis=1) if direction > 0 else own.max(axis=1)
    pin = np.exp(1j * own) * bores  # pin centres there
    d = a - pin
    arm = direction * np.imag(np.conj(d) * pin) / np.abs(d)  # d|A − P|/dψ, ≥ 0 at the contact
    r1 = np.full(own.shape, out.output_pin_diameter / 2)
    r2 = np.full(own.shape, -out.bore_diameter / 2)
    return _Side(first, direction * (own - first[:, None]), np.maximum(arm, 0.0), r1, r2)


def _balance(load: Load, side: _Side, torque_nmm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The turn ``ψ ≥ 0`` beyond the first contact that carries ``torque_nmm`` [N·mm] at
    each angle, and every contact's force [N] there."""
    arm, gap = side.arm, side.gap
    rows = np.arange(gap.shape[0])
    torque_nmm = np.broadcast_to(np.asarray(torque_nmm, dtype=float), rows.shape)
    # Any one contact carrying the torque alone bounds the turn from above (every other
    # contact helps): the best of them, over the contacts that can (an arm near zero, a
    # pin on the line of centres, cannot).
    with np.errstate(divide="ignore", invalid="ignore"):
        alone = approach(load, torque_nmm[:, None] / arm, side.r1, side.r2)
        bound = np.where((arm > 0) & np.isfinite(alone), gap + alone / arm, np.inf)
    hi = bound.min(axis=1) * (1 + 1e-9) + 1e-300
    if not np.all(np.isfinite(hi)):
        raise LoadError("rated_torque_nm", "no contact can carry this torque within the line-contact formula")
    lo = np.zeros_like(hi)

    def fdf(psi: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = arm[i] * (psi[:, None] - gap[i])
        f, slope = force(load, w, side.r1[i], side.r2[i])
        return (f * arm[i]).sum(axis=1) - torque_nmm[i], (slope * arm[i] ** 2).sum(axis=1)

    psi, converged = rtsafe(fdf, lo, hi, 0.5 * hi, 1e-16)
    if not converged.all():
        raise RuntimeError("a loaded balance did not converge")
    w = arm * (psi[:, None] - gap)
    if overloaded(load, w, side.r1, side.r2).any():
        raise LoadError(
            "rated_torque_nm",
            "a contact is loaded past the line-contact formula (its half-width outgrows the "
            "radii): the torque is far too high for this face width and material (youngs_modulus_mpa)",
        )
    forces, _ = force(load, w, side.r1, side.r2)
    return psi, forces


def twist(
    drive: Drive,
    load: Load,
    angles: np.ndarray,
    delta: np.ndarray,
    clearance: np.ndarray | None,
    torque_nm: float,
    placement: Placement | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Output angle [rad] at each input angle with the input held and the output loaded by
    ``torque_nm`` (> 0 resists the input's positive motion, < 0 the other way; its sign
    picks the lag or the lead contacts), and the ring-pin forces ``(A, N)`` [N].

    ``clearance`` is each bore's whole radial clearance (designed plus error) [mm]; None
    without an output mechanism (the twist is then the disc's). ``placement``: one case's
    parts off their places (:class:`montecarlo.model.places.Placement`, None: as designed)."""
    direction = 1 if torque_nm > 0 else -1
    t = abs(torque_nm) * 1000.0  # N·mm
    ring_place = None
    if placement is not None and placement.ring_moved:
        ring_place = (placement.pin_radial[0], placement.pin_tangential[0], placement.eccentricity_error[0])
    ring = _ring_side(drive, angles, delta, direction, ring_place)
    psi, forces = _balance(load, ring, t)
    disc = -angles / drive.z1 + ring.first + direction * psi
    if drive.output is None or clearance is None:
        return disc, forces
    places = (None,) * 3
    if placement is not None:
        centres = part_centres(drive, placement)
        places = (drive.eccentricity + placement.eccentricity_error[0], *(None if c is None else c[0] for c in centres))
    bores = _bore_side(drive, angles, disc, clearance, direction, places)
    if np.isnan(bores.gap).any():  # a bore that holds its pin at no flange angle
        raise AssemblyError("bores", "the parts' places leave an output pin no room in its bore at some input angle")
    turn, _ = _balance(load, bores, t)
    return bores.first + direction * turn, forces


def check_load(drive: Drive, load: Load) -> None:
    """Refuse a load the drive cannot carry even without errors: its contacts at the rated
    torque past the line-contact formula (a torque far too high for the face width and the
    material). A drive with errors carries on fewer pins; a sample that overloads then has
    NaN figures and fails every limit."""
    angles = np.arange(drive.ring_pins) * (2 * np.pi / drive.ring_pins) + np.pi / (3 * drive.ring_pins)
    delta = np.zeros(drive.z1)
    clearance = np.zeros(drive.output.output_pins) + drive.designed_bore_clearance if drive.output else None
    try:
        twist(drive, load, angles, delta, clearance, load.rated_torque_nm)
    except LoadError as error:
        raise LoadError(
            "rated_torque_nm",
            f"{error.message} even without errors, at {load.rated_torque_nm:g} N·m on a {load.face_width_mm:g} mm face "
            f"of {load.youngs_modulus_mpa:g} MPa: lower the torque or widen the face",
        ) from None


def solve_loaded(
    drive: Drive,
    profile_error: np.ndarray,
    bore_error: np.ndarray | None,
    load: Load,
    angles_per_pitch: int = 4,
    ring_error: np.ndarray | None = None,
    placement: Placement | None = None,
) -> dict[str, np.ndarray]:
    """The loaded figures of each sample (:data:`FIGURES`), over one input turn.

    ``profile_error`` ``(S, z1)``, ``bore_error`` ``(S, N_cs)`` (beyond the designed
    clearance), ``ring_error`` ``(S, N)`` [mm] and ``placement``, as
    :func:`montecarlo.model.kinematics.solve` takes them. The turn is sampled at
    ``angles_per_pitch`` input angles per ring-pin pitch. Parts off their places that stand
    into each other are refused where this grid sees it (a pin below the valley roots, a
    bore that holds its pin at none of its angles, plays that cross); the rigid solver's
    finer checks are the caller's (``montecarlo evaluate`` solves the rigid figures first).
    """
    lobes = np.atleast_2d(np.asarray(profile_error, dtype=float))
    s = lobes.shape[0]
    delta = pair_errors(drive, lobes, None if ring_error is None else np.atleast_2d(ring_error))
    angles = np.arange(drive.ring_pins * angles_per_pitch) * (2 * np.pi / (drive.ring_pins * angles_per_pitch))
    bores = drive.output is not None
    if bores:
        errors = np.zeros((s, drive.output.output_pins)) if bore_error is None else np.atleast_2d(bore_error)
        clearance = errors + drive.designed_bore_clearance
    out = {name: np.empty(s) for name in FIGURES}
    rated, test = load.rated_torque_nm, load.test_torque
    for i in range(s):
        c = clearance[i] if bores else None
        place = None if placement is None else placement[i : i + 1]
        if place is not None and place.ring_moved:  # as the rigid solver refuses them
            check_ring_room(drive, case_errors(drive, lobes[i : i + 1], None if ring_error is None else
                                               np.atleast_2d(ring_error)[i : i + 1], place))  # fmt: skip
        plus, _ = twist(drive, load, angles, delta[i], c, test, place)
        minus, _ = twist(drive, load, angles, delta[i], c, -test, place)
        if place is not None and np.any(plus - minus < -ROOM):
            raise AssemblyError("ring", "the parts' places leave the drive no room at some input angle")
        half, _ = twist(drive, load, angles, delta[i], c, rated / 2, place)
        full, forces = twist(drive, load, angles, delta[i], c, rated, place)
        out["loaded_lost_motion_arcmin"][i] = (plus - minus).max() * ARCMIN_PER_RAD
        out["torsional_stiffness_nm_per_arcmin"][i] = ((rated - rated / 2) / ((full - half) * ARCMIN_PER_RAD)).min()
        te = full + angles / drive.z1
        out["loaded_te_pp_arcsec"][i] = (te.max() - te.min()) * ARCSEC_PER_RAD
        out["max_pin_force_n"][i] = forces.max()
        carrying = (forces > CARRYING * forces.max(axis=1, keepdims=True)).sum(axis=1)
        out["pins_in_contact_min"][i], out["pins_in_contact_max"][i] = carrying.min(), carrying.max()
    return out


def solve_loaded_or_nan(
    drive: Drive,
    profile_error: np.ndarray,
    bore_error: np.ndarray | None,
    load: Load,
    angles_per_pitch: int = 4,
    ring_error: np.ndarray | None = None,
    placement: Placement | None = None,
) -> dict[str, np.ndarray]:
    """:func:`solve_loaded` one sample at a time: a sample the reference refuses (a contact
    loaded past the line-contact formula) or cannot balance gets NaN figures, and the other
    samples are not lost (as :func:`montecarlo.model.kinematics.solve_or_nan` for the rigid)."""
    delta = np.atleast_2d(np.asarray(profile_error, dtype=float))
    out = {name: np.full(len(delta), np.nan) for name in FIGURES}
    for i in range(len(delta)):
        try:
            one = solve_loaded(drive, delta[i : i + 1], None if bore_error is None else bore_error[i : i + 1], load,
                               angles_per_pitch, None if ring_error is None else ring_error[i : i + 1],
                               None if placement is None else placement[i : i + 1])  # fmt: skip
        except (LoadError, RuntimeError, AssemblyError):
            continue
        for name in FIGURES:
            out[name][i] = one[name][0]
    return out
