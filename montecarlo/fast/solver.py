"""Fast path for many samples: exact contacts tabulated over the profile error (docs/model.md §7.2).

On a fixed grid of input angles over one turn, ring pin ``k`` at grid angle ``a``
touches one lobe ``ℓ(a, k)`` in each turning direction, and its disc rotation ``λ``
depends on that lobe's profile error ``δ`` alone. So ``λ(δ)``, the rate ``dλ/dφ1`` and
its derivative are tabulated once per drive, for every ``(a, k)``, as polynomials in
``x = sqrt(α + β δ)`` fitted to exact solves (:func:`montecarlo.model.envelope.flank_contact`)
at Chebyshev nodes:

* ``x = sqrt(δ/δ_max)`` for a contact that exists over the whole zone: ``λ`` is analytic
  in ``δ`` on a pin's own flank and grows like ``sqrt δ`` across a root;
* ``x = sqrt(1 − δ/δ_tip)`` for a contact near a lobe tip that exists only while
  ``δ < δ_tip``: ``λ`` is analytic in ``x`` there, the rate like ``1/x``.

A sample then costs, per grid point, a Horner evaluation of the one to three contacts
that can carry there (the compiled kernels of :mod:`montecarlo.fast.kernels`, which also
say how the carriers are found, the switches solved and lost motion and backlash
computed). Switches are solved with exact contacts, started from the tables.

The fast path hands a sample to the exact solver (:func:`montecarlo.model.kinematics.solve`)
when it cannot vouch for it (:data:`montecarlo.fast.kernels.STATUS` lists why). Every run
also re-solves a random subset exactly and records the largest difference
(:mod:`montecarlo.mc.chunks`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.envelope import contact_lobe, flank_contact, nearest_valley
from ..model.geometry import Drive
from ..model.kinematics import ARCMIN_PER_RAD, ARCSEC_PER_RAD, solve_or_nan
from ..model.places import Placement
from ..numerics.threads import in_slices
from . import kernels

_NODES = 14  # Chebyshev nodes of each fit
_DEGREE = 8  # polynomial degree in x
_RELIABLE = 1e-4  # largest relative fit error (λ and rate) of a contact the fast path trusts
_RATE_STEP = 1e-6  # [rad] central difference of the exact rate, for d²λ/dφ1²


def _horner(coefficients: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``Σ c_i x^(D−i)`` with ``coefficients`` ``(..., D+1)`` broadcast against ``x``."""
    result = coefficients[..., 0] * x
    for i in range(1, coefficients.shape[-1] - 1):
        result += coefficients[..., i]
        result *= x
    result += coefficients[..., -1]
    return result


@dataclass(frozen=True)
class _Table:
    """Tabulated contacts of one turning direction, ``(A, K)`` per entry (K kept pins)."""

    pin: np.ndarray  # ring pin of each kept contact (padding repeats a kept one)
    lobe: np.ndarray  # lobe it touches
    alpha: np.ndarray  # x = sqrt(alpha + beta δ); the contact exists while alpha + beta δ >= 0
    beta: np.ndarray
    low: np.ndarray  # polynomials are in v = (x − low)/span: x over the zone maps to [0, 1]
    span: np.ndarray
    tip: np.ndarray  # bool: x = sqrt(1 − δ/δ_tip) (else sqrt(u² + δ/c))
    rotation: np.ndarray  # (A, K, D+1) λ [rad]
    rate: np.ndarray  # (A, K, D+1) x·dλ/dφ1 [-]
    curvature: np.ndarray  # (A, K, D+1) x³·d²λ/dφ1² [1/rad]
    kept: np.ndarray  # bool: a contact that can carry (else padding)
    trusted: np.ndarray  # bool: fit error below _RELIABLE and not padding


def tabulated_errors(
    profile_error: np.ndarray, z1: int, limit: float, ring_error: np.ndarray | None = None, pins: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """``profile_error`` ``(S, z1)`` and ``ring_error`` ``(S, pins)`` (zeros for None) as
    contiguous arrays, checked against a table's range: every offset a pin meets on a lobe,
    ``δ_j + r_k``, in ``[0, limit]`` [mm], and every ``δ_j ≥ 0``; a ``ValueError`` otherwise (a caller's bug:
    studies draw inside it)."""
    delta = np.ascontiguousarray(profile_error, dtype=float)
    if delta.ndim != 2 or delta.shape[1] != z1:
        raise ValueError(f"profile_error must have shape (S, {z1})")
    s = delta.shape[0]
    ring = np.zeros((s, pins)) if ring_error is None else np.ascontiguousarray(ring_error, dtype=float)
    if ring.shape != (s, pins) or not np.isfinite(ring).all():
        raise ValueError(f"ring_error must be finite, of shape ({s}, {pins})")
    if not np.isfinite(delta).all():
        raise ValueError("profile errors must be finite")
    low = delta.min(axis=1, initial=np.inf) + ring.min(axis=1, initial=0.0 if pins == 0 else np.inf)
    high = delta.max(axis=1, initial=-np.inf) + ring.max(axis=1, initial=0.0 if pins == 0 else -np.inf)
    if np.any(low < 0) or np.any(high > limit * (1 + 1e-12)):
        raise ValueError(f"profile errors (with the ring pins') must lie in [0, {limit}] mm for this table")
    if np.any(delta < 0):  # material added to the disc: its reach, which bounds pins moved out (contact.inward)
        raise ValueError("profile errors must not be negative (material removed), as the exact solver takes them")
    return delta, ring


def bore_phases(drive: Drive, phi: np.ndarray) -> tuple[np.ndarray, ...]:
    """Each bore's range of output angle relative to the disc, disc at nominal, at input
    angles ``phi`` ``(...)``: ``m, dm/dw, d²m/dw²`` (the range's centre, in the bore's phase
    ``w = φ1·(1 + 1/z1) − β_j``) and ``g, dg/dw, d²g/dw²`` (``|A_j| − r``, the bore centre's
    distance from the flange's centre less the bolt circle radius), ``(..., N_cs)`` each
    (docs/model.md §5.2). A disc at ``λ`` from nominal moves every phase by ``−λ``."""
    out = drive.output
    radius = out.bolt_circle_diameter / 2
    eps = drive.eccentricity / radius
    w = np.asarray(phi)[..., None] * (1 + 1 / drive.z1) - out.bore_angles
    c, s = np.cos(w), np.sin(w)
    square = 1 + 2 * eps * c + eps**2
    q = np.sqrt(square)
    m = np.arctan2(eps * s, 1 + eps * c)
    m1 = (eps * c + eps**2) / square
    m2 = -eps * s * (1 - eps**2) / square**2
    g = radius * (2 * eps * c + eps**2) / (q + 1)
    g1 = -radius * eps * s / q
    g2 = radius * (-eps * c / q - eps**2 * s**2 / q**3)
    return m, m1, m2, g, g1, g2


def place_array(
    drive: Drive, placement: Placement | None, cases: int, bores: bool, place_limit: float
) -> tuple[np.ndarray, np.ndarray]:
    """The kernels' ``places`` ``(S, 2N + 1 [+ 4 N_cs])`` (``(S, 0)`` for none), checked
    against ``place_limit``; and how far each bore, its pin and the eccentric moved in all
    ``(S, N_cs)`` [mm], which widens the bores' tables."""
    if placement is None:
        return np.zeros((cases, 0)), np.zeros((cases, 1))
    if placement.cases != cases:
        raise ValueError(f"placement has {placement.cases} cases, profile_error {cases}")
    shift = np.abs(placement.eccentricity_error)
    pins = np.hypot(placement.pin_radial, placement.pin_tangential) + shift[:, None]
    if pins.max(initial=0.0) > place_limit * (1 + 1e-12):
        raise ValueError(
            f"a ring pin sits {pins.max():.3g} mm off its place relative to the disc's centre, beyond this "
            f"table's place_limit of {place_limit:.3g} mm"
        )
    parts = [placement.pin_radial, placement.pin_tangential, placement.eccentricity_error[:, None]]
    moved = np.zeros((cases, 1))
    if bores and placement.bores_moved:
        parts += [placement.bore_radial, placement.bore_tangential, placement.output_pin_radial,
                  placement.output_pin_tangential]  # fmt: skip
        bore = np.hypot(placement.bore_radial, placement.bore_tangential)
        moved = bore + np.hypot(placement.output_pin_radial, placement.output_pin_tangential) + shift[:, None]
    elif bores:
        moved = np.repeat(shift[:, None], drive.output.output_pins, axis=1)
    return np.ascontiguousarray(np.concatenate(parts, axis=1), dtype=float), moved


_NO_BORES = kernels.BoreTables(np.zeros((1, 1, 6)), np.array([0.0, 1.0]), np.zeros((1, 1, kernels.LEVELS + 1, 4)))


class FastSolver:
    """Tabulated fast solver for one drive and a bound on the profile error.

    Parameters
    ----------
    drive : Drive
    profile_limit : float
        Largest profile error any lobe will have [mm] (zone plus designed modification).
    angles_per_pitch : int
        Grid points per ring-pin pitch over one input turn.
    bore_limit : float
        Largest bore clearance error the solver will see [mm], for the bores' bounds
        (larger clearances still solve, with every bore checked everywhere).
    place_limit : float
        Largest distance a ring pin will sit off its place relative to the disc's centre
        (its own displacement and the eccentricity's error) [mm]: the pins that can carry
        are kept for it (docs/model.md §2.4).
    bore_place_limit : float
        Largest distance a bore, its output pin and the eccentric will sit off their places
        in all [mm], for the bores' bounds.
    """

    exact_angles_per_pitch = 24  # grid of the exact solver for the samples it takes over

    ANGLES_PER_PITCH = 16  # the grid of the tables

    def __init__(
        self,
        drive: Drive,
        profile_limit: float,
        angles_per_pitch: int = ANGLES_PER_PITCH,
        bore_limit: float = 0.0,
        place_limit: float = 0.0,
        bore_place_limit: float = 0.0,
    ):
        if not profile_limit > 0:
            raise ValueError("profile_limit must be positive")
        if not (place_limit >= 0 and bore_place_limit >= 0):
            raise ValueError("place_limit and bore_place_limit must be non-negative")
        self.drive = drive
        self.profile_limit = float(profile_limit)
        self.place_limit = float(place_limit)
        self.bore_place_limit = float(bore_place_limit)
        self.angles_per_pitch = angles_per_pitch
        count = drive.ring_pins * angles_per_pitch
        # Grid point i at (i − 1/2) h, from −h/2 to 2π + h/2: half a step off the pitch
        # points, so no grid point puts a pin exactly on a lobe root (where the rate at zero
        # error is a 0/0 quotient). λ does not repeat after one turn with per-tooth errors
        # (the disc has moved one tooth), so the turn is covered without wrapping round;
        # the half steps beyond it repeat configurations the turn has anyway.
        self.spacing = 2 * np.pi / count
        self.grid = (np.arange(count + 2) - 0.5) * self.spacing
        self.tables = {direction: self._build(direction) for direction in (+1, -1)}
        self.packed = self._pack()
        self.bore_limit = float(bore_limit)
        self.parallel = True  # samples across this process's threads (off in worker processes)
        self._bores: kernels.BoreTables | None = None
        self._bores_range = (0.0, 0.0)  # the clearances the bores' tables cover [mm]

    # ----------------------------------------------------------------- tables

    def _build(self, direction: int) -> _Table:
        """Fit every pin over the first pitch, then lay the fits over the whole turn.

        The drive repeats itself one pitch on: at ``φ1 + 2π/N`` pin ``k + 1`` is where pin
        ``k`` was at ``φ1``, one lobe further on (the whole picture turned by ``2π/N``),
        with the same ``λ(δ)``. So one pitch of fits serves every pitch of the turn.
        """
        drive = self.drive
        n = drive.ring_pins
        per_pitch = self.angles_per_pitch
        base = self._fit(self.grid[:per_pitch], direction)

        rows = np.arange(self.grid.size)
        b, m = rows % per_pitch, rows // per_pitch
        pins = np.arange(n)
        source = (pins[None, :] - m[:, None]) % n  # base pin of (row, pin)

        def lay(x: np.ndarray) -> np.ndarray:
            return x[b[:, None], source]

        # Keep the contacts that can carry: λ at zero error within the extreme carrier λ
        # possible inside the zone (a contact's λ grows with its lobe's error), and their
        # grid neighbours (a carrier is interpolated to the next grid point).
        floor, at_limit, exists_at_limit = lay(base["floor"]), lay(base["at_limit"]), lay(base["exists_at_limit"])
        bound = np.where(exists_at_limit, at_limit, direction * np.inf)
        bound = bound.min(axis=1) if direction > 0 else bound.max(axis=1)
        alive = lay(base["tip_gap"]) > 1e-12
        keep = alive & (direction * (floor - bound[:, None]) <= 1e-15)
        keep[1:] |= keep[:-1]
        keep[:-1] |= keep[1:].copy()
        keep &= alive
        width = int(keep.sum(axis=1).max())
        order = np.argsort(~keep, axis=1, kind="stable")[:, :width]  # kept pins first
        kept = np.take_along_axis(keep, order, 1)
        order = np.where(kept, order, order[:, :1])  # padding repeats the first kept contact
        base_pin = np.take_along_axis(source, order, 1)
        at = (b[:, None], base_pin)
        angle = np.broadcast_to(self.grid[:, None], order.shape)
        return _Table(
            pin=order,
            lobe=contact_lobe(drive, angle, order, direction),
            alpha=base["alpha"][at],
            beta=base["beta"][at],
            low=base["low"][at],
            span=base["span"][at],
            tip=base["tip"][at],
            rotation=base["rotation"][at],
            rate=base["rate"][at],
            curvature=base["curvature"][at],
            kept=kept,
            trusted=kept & (base["error"][at] <= _RELIABLE),
        )

    def _fit(self, angles: np.ndarray, direction: int) -> dict[str, np.ndarray]:
        """Polynomial fits of every pin's contact at ``angles`` ``(A,)``: arrays ``(A, K, ...)``."""
        drive, limit = self.drive, self.profile_limit
        a, k = angles.size, drive.ring_pins
        angle = np.broadcast_to(angles[:, None], (a, k))
        pin = np.broadcast_to(np.arange(k)[None, :], (a, k))
        rho = np.abs(drive.pin_circle_radius * np.exp(2j * np.pi * pin / k) - drive.eccentricity * np.exp(1j * angle))
        # The flank reaches radius R + e − δ at its tip: the pin touches while δ <= that gap.
        tip_gap = drive.pin_circle_radius + drive.eccentricity - rho
        # The offsets that bound which pins can carry: none and the zone's largest; with parts
        # off their places by up to w, a pin meets the designed contact's within δ ± w.
        w = self.place_limit
        ends = flank_contact(drive, angle[..., None], pin[..., None], np.array([0.0, limit, -w, limit + w]), direction)
        if w == 0:
            ends = type(ends)(ends.rotation[..., :2], ends.rate[..., :2])
        else:  # a pin that meets no flank at −w stands into the disc there: it may carry
            floor = np.where(np.isfinite(ends.rotation[..., 2]), ends.rotation[..., 2], -direction * np.inf)
            ends = type(ends)(np.stack([floor, ends.rotation[..., 3]], axis=-1), ends.rate[..., 2:])
        # Near a lobe root the pin-centre curve is a parabola, |Γ| ≈ R − e − δ + c (θ − root)²,
        # so a pin at offset u from the root touches at |θ − root| = sqrt(u² + δ/c): λ is
        # analytic in x = sqrt(u² + δ/c) on both flanks. Within twice the zone of a lobe tip
        # the contact ends at δ_tip like a square root: there x = sqrt(1 − δ/δ_tip).
        r, e, z1 = drive.pin_circle_radius, drive.eccentricity, drive.z1
        c = r * e * z1 * z1 / (2 * (r - e))
        _, offset = nearest_valley(drive, angle, pin)
        tip = tip_gap < 2 * limit
        alpha = np.where(tip, 1.0, offset**2)
        beta = np.where(tip, -1.0 / tip_gap, 1.0 / c)
        low = np.where(tip, np.sqrt(np.clip(1 - limit / tip_gap, 0.0, None)), np.abs(offset))  # x at one end
        high = np.where(tip, 1.0, np.sqrt(offset**2 + limit / c))  # and at the other
        span = high - low
        # Chebyshev points of the first kind: inside (0, 1), clear of a tip's end where the
        # contact sits on the tip itself and its rate is a 0/0 quotient.
        unit = 0.5 * (1 - np.cos(np.pi * (2 * np.arange(_NODES) + 1) / (2 * _NODES)))
        nodes = low[..., None] + span[..., None] * unit  # (A, K, M): x over the zone
        middle = 0.5 * (nodes[..., 1:] + nodes[..., :-1])

        def exact(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            delta = np.clip((x**2 - alpha[..., None]) / beta[..., None], 0.0, limit)
            # At a tip's end (x = 0) the contact is at the tip itself: stay a hair inside.
            delta = np.where(tip[..., None], np.minimum(delta, tip_gap[..., None] * (1 - 1e-10)), delta)
            x = np.sqrt(np.clip(alpha[..., None] + beta[..., None] * delta, 0.0, None))
            here = flank_contact(drive, angle[..., None], pin[..., None], delta, direction)
            ahead = flank_contact(drive, angle[..., None] + _RATE_STEP, pin[..., None], delta, direction)
            behind = flank_contact(drive, angle[..., None] - _RATE_STEP, pin[..., None], delta, direction)
            curvature = (ahead.rate - behind.rate) / (2 * _RATE_STEP)
            # The rate goes like 1/x (at a tip and, by a 0/0 limit, near a root), its
            # derivative like 1/x³: fit x·rate and x³·curvature, which are smooth.
            return here.rotation, here.rate * x, curvature * x**3

        # Least squares on each contact's own nodes, in v = (x − low)/(1 − low) on [0, 1].
        pseudo = np.linalg.pinv(np.vander(unit, _DEGREE + 1))  # (D+1, M)
        node_value, node_rate, node_curvature = exact(nodes)

        def fit(values: np.ndarray) -> np.ndarray:
            # Fitted in the unit variable, then re-expanded in x (a shift and a scale).
            return np.einsum("dm,akm->akd", pseudo, np.where(np.isfinite(values), values, 0.0))

        rotation, rate, curvature = fit(node_value), fit(node_rate), fit(node_curvature)
        check_value, check_rate, _ = exact(middle)
        value_scale = np.abs(node_value).max(axis=-1, keepdims=True) + 1e-15
        rate_scale = np.abs(node_rate).max(axis=-1, keepdims=True) + 1e-9
        with np.errstate(invalid="ignore"):
            unit_middle = 0.5 * (unit[1:] + unit[:-1])
            value_error = np.abs(_horner(rotation[..., None, :], unit_middle) - check_value) / value_scale
            rate_error = np.abs(_horner(rate[..., None, :], unit_middle) - check_rate) / rate_scale
        error = np.nan_to_num(np.maximum(value_error, rate_error), nan=np.inf).max(axis=-1)
        return {
            "floor": ends.rotation[..., 0],
            "at_limit": ends.rotation[..., 1],
            "exists_at_limit": tip_gap >= limit + w,
            "tip_gap": tip_gap,
            "alpha": alpha, "beta": beta, "low": low, "span": span, "tip": tip,
            "rotation": rotation, "rate": rate, "curvature": curvature,
            "error": np.where(tip_gap > 1e-12, error, np.inf),
        }  # fmt: skip

    # ----------------------------------------------------------------- compiled form

    def _pack(self) -> kernels.Tables:
        """Both directions' tables as one :class:`montecarlo.fast.kernels.Tables` (lead negated)."""
        drive, limit = self.drive, self.profile_limit
        tables = [self.tables[+1], self.tables[-1]]
        count, n = self.grid.size, drive.ring_pins
        width = max(t.pin.shape[1] for t in tables)

        def stacked(name: str, sign: bool = False) -> np.ndarray:
            parts = []
            for d, t in enumerate(tables):
                x = getattr(t, name)
                pad = [(0, 0), (0, width - x.shape[1])] + [(0, 0)] * (x.ndim - 2)
                x = np.pad(x, pad)
                parts.append(-x if sign and d == 1 else x)
            return np.ascontiguousarray(np.stack(parts))

        kept = stacked("kept")
        pin, lobe = stacked("pin"), stacked("lobe")
        alpha, beta, low = stacked("alpha"), stacked("beta"), stacked("low")
        span = np.where(kept, stacked("span"), 1.0)
        rotation = stacked("rotation", sign=True)
        slot_of = np.full((2, count, n), -1, np.int64)
        d_index, a_index, k_index = np.nonzero(kept)
        slot_of[d_index, a_index, pin[d_index, a_index, k_index]] = k_index

        # μ at the profile-error levels, then bounds valid between levels (μ grows with δ).
        levels = np.linspace(0.0, limit, kernels.LEVELS + 1)
        with np.errstate(invalid="ignore"):
            x = np.sqrt(alpha[..., None] + beta[..., None] * levels)
            mu = _horner(rotation[..., None, :], (x - low[..., None]) / span[..., None])
        mu = np.where(np.isfinite(x) & kept[..., None], mu, np.inf)
        low_bound = np.minimum.accumulate(mu[..., ::-1], axis=-1)[..., ::-1]
        with np.errstate(invalid="ignore"):
            high_bound = np.where(np.isinf(mu), np.inf, np.maximum.accumulate(mu, axis=-1))
        high_bound = np.where(np.isinf(mu), np.inf, high_bound)
        with np.errstate(invalid="ignore"):
            low_bound = low_bound - (1e-15 + kernels.MARGIN * np.abs(low_bound))
            high_bound = high_bound + (1e-15 + kernels.MARGIN * np.abs(high_bound))
        low_bound = np.nan_to_num(low_bound, nan=np.inf)

        steps = kernels.BLOCK_STEPS
        blocks = -(-(count - 1) // steps)
        per_block = [[{} for _ in range(blocks)] for _ in range(2)]
        for d in range(2):
            for b in range(blocks):
                entities = per_block[d][b]
                for i in range(steps + 1):
                    a = b * steps + i
                    if a >= count:
                        break
                    for k in np.flatnonzero(kept[d, a]):
                        entities.setdefault((int(pin[d, a, k]), int(lobe[d, a, k])), {})[i] = int(k)
        most = max(len(e) for side in per_block for e in side)
        entity_count = np.zeros((2, blocks), np.int64)
        entity_pin = np.zeros((2, blocks, most), np.int64)
        entity_lobe = np.zeros((2, blocks, most), np.int64)
        entity_slot = np.full((2, blocks, most, steps + 1), -1, np.int64)
        lower = np.full((2, blocks, most, levels.size + 1), np.inf)
        upper = np.full((2, blocks, most, levels.size + 1), np.inf)
        lower[..., kernels.UNBOUNDED] = -np.inf  # the level of no bound (parts off their places)
        for d in range(2):
            for b in range(blocks):
                points = min(steps + 1, count - b * steps)
                entity_count[d, b] = len(per_block[d][b])
                for e, ((p, ell), at) in enumerate(per_block[d][b].items()):
                    entity_pin[d, b, e], entity_lobe[d, b, e] = p, ell
                    rows = np.array(sorted(at))
                    ks = np.array([at[i] for i in rows])
                    entity_slot[d, b, e, rows] = ks
                    a = b * steps + rows
                    lower[d, b, e, :-1] = low_bound[d, a, ks].min(axis=0)
                    if rows.size == points:
                        upper[d, b, e, :-1] = high_bound[d, a, ks].max(axis=0)

        out = drive.output
        bore_angles = out.bore_angles if out is not None else np.zeros(1)
        bolt_radius = out.bolt_circle_diameter / 2 if out is not None else 1.0
        # One row per contact: ALPHA .. TRUSTED, then the three polynomials.
        assert rotation.shape[-1] == kernels.TERMS
        contacts = np.concatenate(
            [np.stack([alpha, beta, low, 1.0 / span, pin, lobe, stacked("trusted")], axis=-1).astype(float),
             rotation, stacked("rate", sign=True), stacked("curvature", sign=True)], axis=-1,
        )  # fmt: skip
        entities = np.concatenate([entity_pin[..., None], entity_lobe[..., None], entity_slot], axis=-1)
        # Every (ring pin, lobe) an entity meets: the offsets whose levels a sample needs.
        met = np.unique(np.stack([entity_pin, entity_lobe], axis=-1).reshape(-1, 2), axis=0)
        return kernels.Tables(
            pairs=np.ascontiguousarray(met, dtype=np.int64),
            contacts=np.ascontiguousarray(contacts),
            slot_of=slot_of,
            entities=np.ascontiguousarray(entities),
            entity_count=entity_count,
            bounds=np.ascontiguousarray(np.stack([lower, upper], axis=-1)),
            grid=np.array([self.spacing, count, blocks, steps, limit], dtype=float),
            geometry=np.array(
                [
                    drive.z1,
                    n,
                    drive.pin_circle_radius,
                    drive.eccentricity,
                    drive.eccentricity / bolt_radius,
                    bolt_radius,
                    drive.pin_radius,
                ],
                dtype=float,
            ),
            bore_angles=np.ascontiguousarray(np.stack([np.cos(bore_angles), np.sin(bore_angles)])),
        )

    def _bore_tables(self, low: float, clearance_high: float) -> kernels.BoreTables:
        """The bores' geometry on the grid, and bounds of each bore's range per block and
        clearance level (from ``low``, the designed clearance less what parts off their places
        can take, to ``clearance_high``) [docs/model.md §5.2]."""
        drive, h = self.drive, self.spacing
        out = drive.output
        radius = out.bolt_circle_diameter / 2
        geometry = np.ascontiguousarray(np.stack(bore_phases(drive, self.grid), axis=-1))
        step = max(clearance_high - low, 1e-9) / kernels.LEVELS
        reach = drive.eccentricity + low + step * np.arange(kernels.LEVELS + 1)  # (L,)
        steps, blocks = kernels.BLOCK_STEPS, int(self.packed.grid[2])
        # Every block sampled at half steps, one step beyond either end: the disc's own
        # rotation λ (far below a step) moves each bore's phase w by λ.
        offsets = np.arange(-2, 2 * steps + 3) * 0.5 * h
        phi = self.grid[np.arange(blocks) * steps][:, None] + offsets  # (B, P)
        m, _, _, g, _, _ = bore_phases(drive, phi)  # (B, P, N_cs)
        q = 1 + g / radius
        share = (reach - g[..., None]) * (reach + g[..., None]) / (4 * radius**2 * q[..., None])  # (B, P, N_cs, L)
        half = 2 * np.arcsin(np.sqrt(np.clip(share, 0.0, 1.0)))
        bounds = []
        for value in (m[..., None] + half, m[..., None] - half):
            slope = np.abs(np.diff(value, axis=1)).max(axis=1)  # (B, N_cs, L)
            margin = 0.5 * slope + 1e-12  # between half steps, by the largest change
            bounds += [value.min(axis=1) - margin, value.max(axis=1) + margin]
        return kernels.BoreTables(
            geometry=geometry,
            clearance=np.array([low, step], dtype=float),
            bounds=np.ascontiguousarray(np.stack(bounds, axis=-1)),
        )

    def solve(
        self,
        profile_error: np.ndarray,
        bore_error: np.ndarray | None = None,
        *,
        ring_error: np.ndarray | None = None,
        placement: Placement | None = None,
        fallback: bool = True,
    ) -> dict[str, np.ndarray]:
        """Kinematic figures of each sample, as :func:`montecarlo.model.kinematics.solve` gives them.

        Parameters
        ----------
        profile_error : ndarray (S, z1)
            Profile error of each lobe [mm], ``0 <= δ <= profile_limit``.
        bore_error : ndarray (S, N_cs) or None
            Radial clearance error of each bore [mm], beyond the designed clearance (as
            :func:`montecarlo.model.kinematics.solve` takes it).
        ring_error : ndarray (S, N) or None
            How much each ring pin's radius falls short of nominal [mm]; with the profile
            error it must stay within ``profile_limit``.
        placement : Placement or None
            Parts off their places (docs/model.md §2.4): a ring pin's distance off its place
            relative to the disc's centre within ``place_limit``. A sample with places has no
            ``φ0`` or ``Δφ`` (NaN), as in the exact solver.
        fallback : bool
            Solve the samples the tables cannot vouch for with the exact solver (default);
            without it their figures are NaN (for searches that only need candidates).

        Returns
        -------
        dict of ndarray (S,)
            ``fluctuation_percent, te_pp_arcsec, phi0_rad, dphi_rad, lost_motion_arcmin``
            and ``exact``, True where the exact solver gave the sample's values (or,
            without ``fallback``, where it would have).
        """
        drive = self.drive
        delta, ring = tabulated_errors(profile_error, drive.z1, self.profile_limit, ring_error, drive.ring_pins)
        s = delta.shape[0]
        bores = drive.output is not None and bore_error is not None
        bore_error = np.asarray(bore_error, dtype=float) if bores else None
        if bores and bore_error.shape != (s, drive.output.output_pins):
            raise ValueError(f"bore_error must have shape ({s}, {drive.output.output_pins})")
        # The kernels take each bore's whole radial clearance: designed plus error.
        clearance = bore_error + drive.designed_bore_clearance if bores else np.zeros((s, 1))
        places, moved = place_array(drive, placement, s, bores, self.place_limit)
        if bores:
            # A bore, its pin or the eccentric off their places by D in all: its range lies
            # between the designed bore's with D less and D more clearance (the kernels' bounds).
            # The tables' range is the solver's own, from the designed clearance less what parts
            # off their places can take to the largest error and that (bore_limit,
            # bore_place_limit): the same tables, and so the same figures, in every worker. A
            # sample outside has every bore checked everywhere; above, the range grows.
            designed = drive.designed_bore_clearance
            low = designed - self.bore_place_limit
            high = max(float((clearance + moved).max(initial=0.0)), designed + self.bore_limit + self.bore_place_limit)
            covered = self._bores_range
            if self._bores is None or low < covered[0] or high > covered[1]:
                self._bores_range = (
                    (low, high) if self._bores is None else (min(low, covered[0]), max(high, covered[1]))
                )
                self._bores = self._bore_tables(*self._bores_range)
            bore_tables = self._bores
        else:
            bore_tables = _NO_BORES
        arrays = (self.packed, bore_tables, delta, ring, places, np.ascontiguousarray(clearance), bores)
        out = np.full((s, 7), np.nan)

        def part(first: int, last: int) -> None:
            kernels.solve_range(*arrays, out, kernels.FIRST + first, kernels.FIRST + last)

        if self.parallel:
            in_slices(part, s)
        else:
            part(0, s)
        deviation, te_max, te_min, play, phi0, phib, status = out.T
        doubtful = status != kernels.OK
        result = {
            "fluctuation_percent": 100 * deviation,
            "te_pp_arcsec": (te_max - te_min) * ARCSEC_PER_RAD,
            "phi0_rad": phi0 if bores else np.full(s, np.nan),
            "dphi_rad": phib - phi0 if bores else np.full(s, np.nan),
            "lost_motion_arcmin": play * ARCMIN_PER_RAD if bores else np.full(s, np.nan),
        }
        if doubtful.any() and not fallback:
            for name in list(result):
                result[name][doubtful] = np.nan
        elif doubtful.any():
            rows = np.flatnonzero(doubtful)
            errors = None if bore_error is None else bore_error[rows]
            # A sample neither can solve gets NaN figures (it then fails every limit).
            exact = solve_or_nan(
                drive, delta[rows], errors, list(result), None if ring_error is None else ring[rows],
                None if placement is None else placement[rows], angles_per_pitch=self.exact_angles_per_pitch,
            )  # fmt: skip
            for name in list(result):
                result[name][rows] = exact[name]
        result["exact"] = doubtful
        return result
