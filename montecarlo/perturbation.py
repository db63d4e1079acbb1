"""Fast path for many samples: exact contacts tabulated over the profile error (MODEL.md §7).

On a fixed grid of input angles over one turn, ring pin ``k`` at grid angle ``a``
touches one lobe ``ℓ(a, k)`` in each turning direction, and its disc rotation ``λ``
depends on that lobe's profile error ``δ`` alone. So ``λ(δ)``, the rate ``dλ/dφ1`` and
its derivative are tabulated once per drive, for every ``(a, k)``, as polynomials in
``x = sqrt(α + β δ)`` fitted to exact solves (:func:`montecarlo.kinematics.flank_contact`)
at Chebyshev nodes:

* ``x = sqrt(δ/δ_max)`` for a contact that exists over the whole zone: ``λ`` is analytic
  in ``δ`` on a pin's own flank and grows like ``sqrt δ`` across a root;
* ``x = sqrt(1 − δ/δ_tip)`` for a contact near a lobe tip that exists only while
  ``δ < δ_tip``: ``λ`` is analytic in ``x`` there, the rate like ``1/x``.

A sample then costs a gather, a Horner evaluation and a minimum over the pins,
vectorised over ``(samples, angles, pins)``. Where the carrier changes between grid
points, the switch is the crossing of the two pins' cubic Hermite curves, and the two
one-sided ratios come from Hermite interpolation of their rates.

The fast path hands a sample to the exact solver (:func:`montecarlo.kinematics.solve`)
when it cannot vouch for it: a poorly fitted contact carries, a switch involves a
contact that appears or disappears at a lobe tip (the disc's angle may jump there), or a
carrier is missing from a neighbouring grid point. Every run also re-solves a random
subset exactly and records the largest difference (:mod:`montecarlo.engine`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Drive
from .kinematics import (
    ARCMIN_PER_RAD,
    ARCSEC_PER_RAD,
    _golden_max,
    _output_range,
    _valley,
    contact_lobe,
    flank_contact,
    fluctuation_of,
    solve,
    switch_gap,
    tooth_envelope,
)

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
    trusted: np.ndarray  # bool: fit error below _RELIABLE and not padding
    fit_error: np.ndarray  # (A, K) largest relative error of λ and rate between the nodes


class PerturbationSolver:
    """Tabulated fast solver for one drive and a bound on the profile error.

    Parameters
    ----------
    drive : Drive
    profile_limit : float
        Largest profile error any lobe will have [mm] (zone plus designed modification).
    angles_per_pitch : int
        Grid points per ring-pin pitch over one input turn.
    """

    exact_angles_per_pitch = 24  # grid of the exact solver for the samples it takes over

    def __init__(self, drive: Drive, profile_limit: float, angles_per_pitch: int = 8):
        if not profile_limit > 0:
            raise ValueError("profile_limit must be positive")
        self.drive = drive
        self.profile_limit = float(profile_limit)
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
            trusted=kept & (base["error"][at] <= _RELIABLE),
            fit_error=np.where(kept, base["error"][at], 0.0),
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
        ends = flank_contact(drive, angle[..., None], pin[..., None], np.array([0.0, limit]), direction)
        # Near a lobe root the pin-centre curve is a parabola, |Γ| ≈ R − e − δ + c (θ − root)²,
        # so a pin at offset u from the root touches at |θ − root| = sqrt(u² + δ/c): λ is
        # analytic in x = sqrt(u² + δ/c) on both flanks. Within twice the zone of a lobe tip
        # the contact ends at δ_tip like a square root: there x = sqrt(1 − δ/δ_tip).
        r, e, z1 = drive.pin_circle_radius, drive.eccentricity, drive.z1
        c = r * e * z1 * z1 / (2 * (r - e))
        _, offset = _valley(drive, angle, pin)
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
            "exists_at_limit": tip_gap >= limit,
            "tip_gap": tip_gap,
            "alpha": alpha, "beta": beta, "low": low, "span": span, "tip": tip,
            "rotation": rotation, "rate": rate, "curvature": curvature,
            "error": np.where(tip_gap > 1e-12, error, np.inf),
        }  # fmt: skip

    # ----------------------------------------------------------------- evaluation

    @staticmethod
    def _x(table: _Table, lobe_error: np.ndarray, index: tuple) -> np.ndarray:
        """``x`` of the contacts ``index`` for their lobe errors; NaN where absent."""
        square = table.alpha[index] + table.beta[index] * lobe_error
        with np.errstate(invalid="ignore"):
            return np.sqrt(square)

    def _values(self, table: _Table, index: tuple, x: np.ndarray):
        """λ, rate and rate derivative of the contacts ``index`` at ``x``."""
        weight = x
        v = (x - table.low[index]) / table.span[index]
        rotation = _horner(table.rotation[index], v)
        with np.errstate(divide="ignore", invalid="ignore"):
            rate = _horner(table.rate[index], v) / weight
            curvature = _horner(table.curvature[index], v) / weight**3
        return rotation, rate, curvature

    def _envelope(self, delta: np.ndarray, direction: int):
        """Carrier slot and λ on the grid ``(S, A)``, and the ``x`` of every contact."""
        table = self.tables[direction]
        s = delta.shape[0]
        lobe_error = np.take(delta, table.lobe.ravel(), axis=1).reshape(s, *table.lobe.shape)
        x = self._x(table, lobe_error, (slice(None), slice(None)))
        rotation = _horner(table.rotation, (x - table.low) / table.span)
        rotation[np.isnan(x)] = direction * np.inf
        slot = rotation.argmin(axis=2) if direction > 0 else rotation.argmax(axis=2)
        value = np.take_along_axis(rotation, slot[..., None], 2)[..., 0]
        a = np.broadcast_to(np.arange(self.grid.size), slot.shape)
        doubtful = ~np.isfinite(value).all(axis=1) | ~table.trusted[a, slot].all(axis=1)
        return value, slot, x, doubtful

    def _carrier_rate(self, direction: int, slot: np.ndarray, x: np.ndarray) -> np.ndarray:
        table = self.tables[direction]
        a = np.broadcast_to(np.arange(self.grid.size), slot.shape)
        s = np.arange(slot.shape[0])[:, None]
        return self._values(table, (a, slot), x[s, a, slot])[1]

    def _slot_of(self, table: _Table, pin: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Slot of ring pin ``pin`` among the kept contacts at grid angle ``a`` (−1 if not kept)."""
        match = (table.pin[a] == pin[:, None]) & table.trusted[a]
        return np.where(match.any(axis=1), match.argmax(axis=1), -1)

    def _ends(self, direction: int, pin: np.ndarray, a: np.ndarray, x: np.ndarray, s: np.ndarray):
        """λ, rate, rate derivative of ``pin`` at grid angles ``a`` and ``a + 1``; ok mask."""
        table = self.tables[direction]
        a1 = a + 1
        out, ok = [], np.ones(pin.shape, bool)
        for where in (a, a1):
            slot = self._slot_of(table, pin, where)
            ok &= slot >= 0
            slot = np.maximum(slot, 0)
            xs = x[s, where, slot]
            ok &= np.isfinite(xs)
            out.append(self._values(table, (where, slot), np.where(np.isfinite(xs), xs, 0.5)))
        return out[0], out[1], ok

    def solve(
        self, profile_error: np.ndarray, bore_clearance: np.ndarray | None = None, *, fallback: bool = True
    ) -> dict[str, np.ndarray]:
        """Kinematic figures of each sample, as :func:`montecarlo.kinematics.solve` gives them.

        Parameters
        ----------
        profile_error : ndarray (S, z1)
            Profile error of each lobe [mm], ``0 <= δ <= profile_limit``.
        bore_clearance : ndarray (S, N_cs) or None
            Total radial clearance of each bore [mm] (designed plus error).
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
        delta = np.asarray(profile_error, dtype=float)
        if delta.ndim != 2 or delta.shape[1] != drive.z1:
            raise ValueError(f"profile_error must have shape (S, {drive.z1})")
        if np.any(delta < 0) or np.any(delta > self.profile_limit * (1 + 1e-12)):
            raise ValueError(f"profile errors must lie in [0, {self.profile_limit}] mm for this table")
        s = delta.shape[0]
        lag = self._envelope(delta, +1)
        fluctuation, te_max, lag_switch, doubtful = self._switches(lag, +1, delta)
        doubtful |= lag[3]
        result = {
            "fluctuation_percent": 100 * fluctuation,
            "te_pp_arcsec": (te_max - self._smooth_minimum(lag)) * ARCSEC_PER_RAD,
        }
        clearance = None
        if drive.output is None or bore_clearance is None:
            result.update(
                phi0_rad=np.full(s, np.nan), dphi_rad=np.full(s, np.nan), lost_motion_arcmin=np.full(s, np.nan)
            )
        else:
            clearance = np.asarray(bore_clearance, dtype=float)
            lead = self._envelope(delta, -1)
            _, _, lead_switch, lead_doubtful = self._switches(lead, -1, delta)
            doubtful |= lead[3] | lead_doubtful
            result["lost_motion_arcmin"] = (
                self._lost_motion(delta, clearance, lag, lag_switch, lead, lead_switch) * ARCMIN_PER_RAD
            )
            phi0, phib = self._backlash(delta, clearance, lag)
            result["phi0_rad"], result["dphi_rad"] = phi0, phib - phi0
        if doubtful.any() and not fallback:
            for name in list(result):
                result[name][doubtful] = np.nan
        elif doubtful.any():
            rows = np.flatnonzero(doubtful)
            extra = None if clearance is None else clearance[rows] - drive.designed_bore_clearance
            exact = solve(drive, delta[rows], extra, angles_per_pitch=self.exact_angles_per_pitch)
            for name in list(result):
                result[name][rows] = getattr(exact, name)
        result["exact"] = doubtful
        return result

    # ----------------------------------------------------------------- pieces

    def _switches(self, envelope_data, direction: int, delta: np.ndarray):
        """Fluctuation, extreme λ and switch points from carrier changes on the grid."""
        value, slot, x, _ = envelope_data
        table, z1, h = self.tables[direction], self.drive.z1, self.spacing
        a_all = np.broadcast_to(np.arange(self.grid.size), slot.shape)
        pin = table.pin[a_all, slot]
        deviation = fluctuation_of(self._carrier_rate(direction, slot, x), z1).max(axis=1)
        extreme = value.max(axis=1) if direction > 0 else value.min(axis=1)
        doubtful = np.zeros(value.shape[0], bool)

        s, a = np.nonzero(pin[:, :-1] != pin[:, 1:])
        p, q = pin[s, a], pin[s, a + 1]
        (lp0, rp0, _), (lp1, rp1, _), ok_p = self._ends(direction, p, a, x, s)
        (lq0, rq0, _), (lq1, rq1, _), ok_q = self._ends(direction, q, a, x, s)
        ok = ok_p & ok_q
        u = np.where(ok, _hermite_root(lp0 - lq0, lp1 - lq1, h * (rp0 - rq0), h * (rp1 - rq1)), 0.5)
        # The switch itself is solved exactly, inside its grid interval: Newton on λ_p − λ_q
        # with exact contacts from the Hermite estimate; where a contact appears or vanishes
        # in the interval (at a lobe tip, where the disc's angle may jump) by bisection.
        lo, hi = self.grid[a], self.grid[a + 1]
        angle = lo + u * h
        for _ in range(4):
            cp, cq = self._exact_pair(direction, delta, s, angle, p, q)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = (cp.rotation - cq.rotation) / (cp.rate - cq.rate)
            angle = np.where(ok, np.clip(angle - np.where(np.isfinite(step), step, 0.0), lo, hi), angle)
        jump = ~ok
        if jump.any():
            left, right = lo[jump].copy(), hi[jump].copy()
            sj, pj, qj = s[jump], p[jump], q[jump]
            for _ in range(50):
                middle = 0.5 * (left + right)
                cp, cq = self._exact_pair(direction, delta, sj, middle, pj, qj)
                with np.errstate(invalid="ignore"):
                    incoming = switch_gap(cp.rotation, cq.rotation, direction) >= 0  # q carries here
                left, right = np.where(incoming, left, middle), np.where(incoming, middle, right)
            angle[jump] = right
        cp, cq = self._exact_pair(direction, delta, s, angle, p, q)
        settled = np.isfinite(cp.rotation) & np.isfinite(cq.rotation)
        settled &= ~ok | (np.abs(cp.rotation - cq.rotation) <= 1e-12 + 1e-7 * np.abs(cp.rotation))
        if jump.any():  # one-sided values either side of the jump
            before, _ = self._exact_pair(direction, delta, s[jump], angle[jump] - 2e-12, p[jump], q[jump])
            cp_rate, cp_rotation = cp.rate.copy(), cp.rotation.copy()
            cp_rate[jump], cp_rotation[jump] = before.rate, before.rotation
            settled[jump] = np.isfinite(before.rotation) & np.isfinite(cq.rotation[jump])
        else:
            cp_rate, cp_rotation = cp.rate, cp.rotation
        doubtful[s[~settled]] = True
        keep = settled
        s, angle, rp, rq = s[keep], angle[keep], cp_rate[keep], cq.rate[keep]
        at_switch = (np.maximum if direction > 0 else np.minimum)(cp_rotation[keep], cq.rotation[keep])
        np.maximum.at(deviation, s, np.maximum(fluctuation_of(rp, z1), fluctuation_of(rq, z1)))
        if direction > 0:
            np.maximum.at(extreme, s, at_switch)
        else:
            np.minimum.at(extreme, s, at_switch)
        return deviation, extreme, (s, angle, at_switch), doubtful

    def _exact_pair(self, direction, delta, s, angle, p, q):
        """Exact contacts of pins ``p`` and ``q`` of samples ``s`` at ``angle``."""
        out = []
        for pin in (p, q):
            lobe = contact_lobe(self.drive, angle, pin, direction)
            out.append(flank_contact(self.drive, angle, pin, delta[s, lobe], direction))
        return out

    def _interpolated(self, direction: int, envelope_data, s: np.ndarray, angle: np.ndarray) -> np.ndarray:
        """Envelope at any angle: Hermite curves of both end carriers of its grid interval."""
        _, slot, x, _ = envelope_data
        table = self.tables[direction]
        position = angle / self.spacing + 0.5  # grid point i sits at (i − 1/2) h
        a = np.clip(np.floor(position).astype(np.int64), 0, self.grid.size - 2)
        u = position - a
        values = []
        for end in (a, a + 1):
            pin = table.pin[end, slot[s, end]]
            (l0, r0, _), (l1, r1, _), ok = self._ends(direction, pin, a, x, s)
            values.append(np.where(ok, _hermite(l0, l1, self.spacing * r0, self.spacing * r1, u), direction * np.inf))
        return np.minimum(*values) if direction > 0 else np.maximum(*values)

    def _smooth_minimum(self, lag_data) -> np.ndarray:
        """Smallest lag over the turn: the grid minimum refined along its carrier."""
        value, slot, x, _ = lag_data
        table, h = self.tables[+1], self.spacing
        s = np.arange(value.shape[0])
        a = value.argmin(axis=1)
        pin = table.pin[a, slot[s, a]]
        best = value[s, a].copy()
        last = self.grid.size - 2
        for start in (np.clip(a - 1, 0, last), np.clip(a, 0, last)):  # the minimum is on one side
            (l0, r0, _), (l1, r1, _), ok = self._ends(+1, pin, start, x, s)
            best = np.where(ok, np.minimum(best, _hermite_min(l0, l1, h * r0, h * r1)), best)
        return best

    def _play(self, phi, lag_value, lead_value, clearance):
        nominal = -phi / self.drive.z1
        return _output_range(self.drive, phi, nominal + lag_value, clearance, +1) - _output_range(
            self.drive, phi, nominal + lead_value, clearance, -1
        )

    def _lost_motion(self, delta, clearance, lag_data, lag_switch, lead_data, lead_switch) -> np.ndarray:
        """Output play, the maximum over one turn [rad].

        The tables locate the peak (the grid and the switch points of both envelopes);
        the peak itself is then found with exact contacts by golden section within one
        grid step of it, as the exact solver does.
        """
        phi = np.broadcast_to(self.grid, lag_data[0].shape)
        on_grid = self._play(phi, lag_data[0], lead_data[0], clearance)
        best = on_grid.max(axis=1)
        where = self.grid[on_grid.argmax(axis=1)]
        for (s, angle, value), direction, other in ((lag_switch, -1, lead_data), (lead_switch, +1, lag_data)):
            if s.size == 0:
                continue
            interpolated = self._interpolated(direction, other, s, angle)
            lag_value, lead_value = (value, interpolated) if direction < 0 else (interpolated, value)
            with np.errstate(invalid="ignore"):
                play = self._play(angle[:, None], lag_value[:, None], lead_value[:, None], clearance[s])[:, 0]
            play = np.where(np.isfinite(play), play, -np.inf)
            order = np.lexsort((play, s))  # per sample, its largest switch play last
            last = np.r_[s[order][1:] != s[order][:-1], True]
            s_best, play_best, angle_best = s[order][last], play[order][last], angle[order][last]
            better = play_best > best[s_best]
            best[s_best[better]] = play_best[better]
            where[s_best[better]] = angle_best[better]

        drive = self.drive

        def exact_play(angles: np.ndarray) -> np.ndarray:
            lag = tooth_envelope(drive, angles, delta, +1).rotation
            lead = tooth_envelope(drive, angles, delta, -1).rotation
            return self._play(angles, lag, lead, clearance)

        return _golden_max(exact_play, where - self.spacing, where + self.spacing, 1e-9)

    def _backlash(self, delta, clearance, lag_data):
        """φ0 and the input angle of the first bore contact, along the interpolated lag [rad]."""
        drive, z1, e, h = self.drive, self.drive.z1, self.drive.eccentricity, self.spacing
        out = drive.output
        bores = out.bolt_circle_diameter / 2 * np.exp(1j * out.bore_angles)
        s_all = np.arange(delta.shape[0])

        def lag_at(angle):
            return self._interpolated(+1, lag_data, s_all, angle)

        def bisect(f, lo, hi):
            for _ in range(55):
                mid = 0.5 * (lo + hi)
                positive = f(mid) > 0
                lo, hi = np.where(positive, lo, mid), np.where(positive, mid, hi)
            return 0.5 * (lo + hi)

        # Phase A: the first grid interval where λ(φ1) − φ1/z1 turns negative.
        below = lag_data[0] - self.grid / z1 < 0
        below[:, 0] = False  # grid point 0 is at −h/2
        first = np.argmax(below, axis=1)
        lo = np.maximum(self.grid[first - 1], 0.0)
        phi0 = bisect(lambda phi: -(lag_at(phi) - phi / z1), lo, self.grid[first])
        phi0 = np.where(delta.max(axis=1) == 0, 0.0, phi0)

        def gap(phi):
            disc = lag_at(phi) - phi / z1
            centre = e * np.exp(1j * phi)[:, None]
            distance = np.abs(centre + (np.exp(1j * disc)[:, None] - 1.0) * bores)
            return (distance - e - clearance).max(axis=1)

        # Phase B: march grid intervals from φ0 until a bore closes.
        position = phi0.copy()
        closed = clearance.min(axis=1) == 0

        def next_point(phi):
            return (np.floor(phi / h + 0.5) + 0.5) * h

        for _ in range(self.grid.size):
            following = next_point(position)
            crossed = (gap(following) >= 0) | closed
            if crossed.all():
                break
            position = np.where(crossed, position, following)
        phib = bisect(gap, position, next_point(position))
        return phi0, np.where(closed, phi0, phib)


def _hermite(y0, y1, m0, m1, u):
    """Cubic Hermite interpolation on ``u ∈ [0, 1]`` with end slopes ``m`` (per unit of u)."""
    u2 = u * u
    u3 = u2 * u
    return (2 * u3 - 3 * u2 + 1) * y0 + (u3 - 2 * u2 + u) * m0 + (3 * u2 - 2 * u3) * y1 + (u3 - u2) * m1


def _hermite_root(y0, y1, m0, m1):
    """Root in [0, 1] of the Hermite cubic with ``y0 <= 0 <= y1`` (or the reverse), by bisection."""
    lo, hi = np.zeros_like(y0), np.ones_like(y0)
    sign = np.where(y0 <= 0, 1.0, -1.0)
    for _ in range(48):
        mid = 0.5 * (lo + hi)
        positive = sign * _hermite(y0, y1, m0, m1, mid) > 0
        lo, hi = np.where(positive, lo, mid), np.where(positive, mid, hi)
    return 0.5 * (lo + hi)


def _hermite_min(y0, y1, m0, m1):
    """Smallest value of the Hermite cubic on [0, 1]."""
    a = 6 * y0 + 3 * m0 - 6 * y1 + 3 * m1  # derivative a u² + b u + c
    b = -6 * y0 - 4 * m0 + 6 * y1 - 2 * m1
    c = m0
    best = np.minimum(y0, y1)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))
        for u in ((-b + root) / (2 * a), (-b - root) / (2 * a), -c / b):
            inside = np.isfinite(u) & (u > 0) & (u < 1)
            value = _hermite(y0, y1, m0, m1, np.where(inside, u, 0.0))
            best = np.where(inside, np.minimum(best, value), best)
    return best
