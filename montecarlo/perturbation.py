"""Fast path for many samples: exact contacts tabulated over the profile error (MODEL.md §7).

On a fixed grid of input angles over one turn, ring pin ``k`` at grid angle ``a``
touches one lobe ``ℓ(a, k)`` (for each turning direction), and its disc rotation
``λ`` depends on that lobe's profile error alone. ``λ(δ)`` is smooth in
``t = sqrt(δ/δ_top)``: analytic in ``δ`` on a pin's own flank, like ``sqrt δ`` across a
root. So it is fitted once per drive, per ``(a, k)``, by a polynomial in ``t`` to exact
solves (:func:`montecarlo.kinematics.flank_contact`) at Chebyshev nodes, together with
the rate ``dλ/dφ1`` and its derivative. A sample then costs a gather, a Horner
evaluation and a minimum over pins, vectorised over ``(samples, angles, pins)``:

* the carrying pin and ``λ`` on the grid;
* where the carrier changes, the switch by cubic Hermite interpolation of both pins'
  ``λ`` (values and rates at the interval ends), and both one-sided ratios there by
  Hermite interpolation of the rates (rates and their derivatives);
* lost motion from the lag and lead envelopes and the closed-form bore play;
* ``φ0`` and ``Δφ`` as roots along the interpolated envelope.

Contacts that can never carry are dropped once per drive: a contact whose ``λ`` at zero
error already exceeds the largest carrier ``λ`` possible inside the zone. The fast path
is an approximation to the exact solver; every run checks it on a subset of samples
(:mod:`montecarlo.engine`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import Drive
from .kinematics import (
    ARCMIN_PER_RAD,
    ARCSEC_PER_RAD,
    _output_range,
    contact_lobe,
    flank_contact,
    ratio_deviation,
    solve,
)

_NODES = 14  # Chebyshev nodes of the fit in t
_DEGREE = 8  # polynomial degree in t = sqrt(δ/δ_top)
_RELIABLE = 1e-6  # largest relative fit error (λ and rate) of a contact used without a check
_RATE_STEP = 1e-5  # [rad] central difference of the exact rate, for dλ²/dφ1²


def _horner(coefficients: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``Σ c_i t^(D−i)`` with ``coefficients`` ``(..., D+1)`` broadcast against ``t``."""
    result = np.multiply(coefficients[..., 0], t)
    for i in range(1, coefficients.shape[-1] - 1):
        result += coefficients[..., i]
        result *= t
    result += coefficients[..., -1]
    return result


@dataclass(frozen=True)
class _Table:
    """Tabulated contacts of one turning direction on the grid, ``(A, K)`` per entry."""

    pin: np.ndarray  # (A, K) ring pin of each kept contact (padded with pin 0)
    lobe: np.ndarray  # (A, K) lobe it touches
    top: np.ndarray  # (A, K) δ range of the fit [mm]; contact exists for δ <= exists_below
    exists_below: np.ndarray  # (A, K) [mm]; −1 for padding
    rotation: np.ndarray  # (A, K, D+1) λ [rad]
    rate: np.ndarray  # (A, K, D+1) dλ/dφ1 [-]
    curvature: np.ndarray  # (A, K, D+1) d²λ/dφ1² [1/rad]
    margin: np.ndarray  # (A, K) relative error bound of a poorly fitted contact; 0 where the fit is good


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

    exact_angles_per_pitch = 24  # grid of the exact solver for samples it takes over

    def __init__(self, drive: Drive, profile_limit: float, angles_per_pitch: int = 8):
        if not profile_limit > 0:
            raise ValueError("profile_limit must be positive")
        self.drive = drive
        self.profile_limit = float(profile_limit)
        n = drive.ring_pins
        self.grid = 2 * np.pi * np.arange(n * angles_per_pitch) / (n * angles_per_pitch)
        self.spacing = float(self.grid[1])
        self.tables = {direction: self._build(direction) for direction in (+1, -1)}

    # ----------------------------------------------------------------- tables

    def _build(self, direction: int) -> _Table:
        drive, grid = self.drive, self.grid
        a, k = grid.size, drive.ring_pins
        angle = np.broadcast_to(grid[:, None], (a, k))
        pin = np.broadcast_to(np.arange(k)[None, :], (a, k))
        rho = np.abs(drive.pin_circle_radius * np.exp(2j * np.pi * pin / k) - drive.eccentricity * np.exp(1j * angle))
        # The flank reaches radius R + e − δ at its tip: the pin touches while δ <= that gap.
        exists_below = drive.pin_circle_radius + drive.eccentricity - rho

        # Keep only contacts that can carry: λ at zero error within the extreme carrier
        # λ possible inside the zone (every contact's λ grows with its lobe's error).
        ends = flank_contact(drive, angle[..., None], pin[..., None], np.array([0.0, self.profile_limit]), direction)
        floor, at_limit = ends.rotation[..., 0], ends.rotation[..., 1]
        bound = at_limit.min(axis=1) if direction > 0 else at_limit.max(axis=1)
        keep = (exists_below > 0) & (direction * (floor - bound[:, None]) <= 1e-15)
        width = int(keep.sum(axis=1).max())
        order = np.argsort(~keep, axis=1, kind="stable")[:, :width]  # kept pins first
        kept = np.take_along_axis(keep, order, 1)
        angle, pin = np.take_along_axis(angle, order, 1), np.take_along_axis(pin, order, 1)
        exists_below = np.where(kept, np.take_along_axis(exists_below, order, 1), -1.0)

        top = np.clip(np.minimum(self.profile_limit, exists_below), 1e-12, None)
        nodes = 0.5 * (1 - np.cos(np.pi * np.arange(_NODES) / (_NODES - 1)))  # [0, 1], ends included
        values, rates, curvatures = self._exact(angle, pin, top[..., None] * nodes**2, direction)
        pseudo = np.linalg.pinv(np.vander(nodes, _DEGREE + 1))  # (D+1, M)

        def fit(y: np.ndarray) -> np.ndarray:
            return np.einsum("dm,akm->akd", pseudo, np.where(np.isfinite(y), y, 0.0))

        rotation, rate, curvature = fit(values), fit(rates), fit(curvatures)
        # Fit quality between the nodes, where the polynomial is least constrained.
        middle = 0.5 * (nodes[1:] + nodes[:-1])
        check_value, check_rate, _ = self._exact(angle, pin, top[..., None] * middle**2, direction)
        with np.errstate(invalid="ignore"):
            value_error = np.abs(_horner(rotation[..., None, :], middle) - check_value) / (np.abs(values[..., -1:]) + 1e-15)
            rate_error = np.abs(_horner(rate[..., None, :], middle) - check_rate) / (np.abs(rates[..., -1:]) + 1e-6)
        error = np.nan_to_num(np.maximum(value_error, rate_error), nan=np.inf).max(axis=-1)
        error = np.where(kept, error, 0.0)
        return _Table(
            pin=pin,
            lobe=contact_lobe(drive, angle, pin, direction),
            top=top,
            exists_below=exists_below,
            rotation=rotation,
            rate=rate,
            curvature=curvature,
            margin=np.where(error > _RELIABLE, np.minimum(4 * error + 1e-3, 0.9), 0.0),
        )

    def _exact(self, angle: np.ndarray, pin: np.ndarray, delta: np.ndarray, direction: int):
        """Exact λ, rate and rate derivative at ``(A, K, M)`` profile errors."""
        h = _RATE_STEP
        here = flank_contact(self.drive, angle[..., None], pin[..., None], delta, direction)
        ahead = flank_contact(self.drive, angle[..., None] + h, pin[..., None], delta, direction)
        behind = flank_contact(self.drive, angle[..., None] - h, pin[..., None], delta, direction)
        return here.rotation, here.rate, (ahead.rate - behind.rate) / (2 * h)

    # ----------------------------------------------------------------- evaluation

    def _contacts(self, table: _Table, delta: np.ndarray, direction: int):
        """λ of every kept contact for every sample: ``(S, A, K)``, and the t values."""
        s = delta.shape[0]
        lobe_error = np.take(delta, table.lobe.ravel(), axis=1).reshape(s, *table.lobe.shape)
        t = np.sqrt(lobe_error / table.top)
        rotation = _horner(table.rotation, t)
        rotation[lobe_error > table.exists_below] = direction * np.inf
        return rotation, t, lobe_error

    def _envelope(self, delta: np.ndarray, direction: int):
        """Carrier on the grid, and which samples a poorly fitted contact may carry."""
        table = self.tables[direction]
        rotation, t, lobe_error = self._contacts(table, delta, direction)
        best = rotation.argmin(axis=2) if direction > 0 else rotation.argmax(axis=2)
        value = np.take_along_axis(rotation, best[..., None], 2)[..., 0]
        if not np.all(np.isfinite(value)):
            raise ValueError("no ring pin touches the disc at some angle: the profile error is too large")
        # A poorly fitted contact could be the carrier if, allowing for its error, it wins.
        optimistic = rotation * (1 - table.margin)
        rival = optimistic.argmin(axis=2) if direction > 0 else optimistic.argmax(axis=2)
        doubtful = np.take_along_axis(np.broadcast_to(table.margin, rotation.shape), rival[..., None], 2)[..., 0] > 0
        doubtful |= np.take_along_axis(np.broadcast_to(table.margin, rotation.shape), best[..., None], 2)[..., 0] > 0
        return value, best, t, doubtful.any(axis=1)

    def _at(self, table: _Table, slot: np.ndarray, a: np.ndarray, t_all: np.ndarray, s: np.ndarray):
        """λ, rate and its derivative of contact ``slot`` at grid angle ``a`` for sample ``s``."""
        t = t_all[s, a, slot]
        return (
            _horner(table.rotation[a, slot], t),
            _horner(table.rate[a, slot], t),
            _horner(table.curvature[a, slot], t),
        )

    def solve(self, profile_error: np.ndarray, bore_clearance: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Kinematic figures of each sample, as :func:`montecarlo.kinematics.solve` gives them.

        Parameters
        ----------
        profile_error : ndarray (S, z1)
            Profile error of each lobe [mm], ``0 <= δ <= profile_limit``.
        bore_clearance : ndarray (S, N_cs) or None
            Total radial clearance of each bore [mm] (designed plus error).

        Returns
        -------
        dict of ndarray (S,)
            ``fluctuation_percent, te_pp_arcsec, phi0_rad, dphi_rad, lost_motion_arcmin``.
        """
        drive = self.drive
        delta = np.asarray(profile_error, dtype=float)
        if delta.ndim != 2 or delta.shape[1] != drive.z1:
            raise ValueError(f"profile_error must have shape (S, {drive.z1})")
        if np.any(delta < 0) or np.any(delta > self.profile_limit * (1 + 1e-12)):
            raise ValueError(f"profile errors must lie in [0, {self.profile_limit}] mm for this table")
        lag, lag_slot, lag_t, doubtful = self._envelope(delta, +1)
        fluctuation, te_max, lag_switch = self._switches(lag, lag_slot, lag_t, +1)
        te_min = self._smooth_minimum(lag, lag_slot, lag_t)
        result = {
            "fluctuation_percent": 100 * fluctuation,
            "te_pp_arcsec": (te_max - te_min) * ARCSEC_PER_RAD,
        }
        nan = np.full(delta.shape[0], np.nan)
        clearance = None
        if drive.output is None or bore_clearance is None:
            result.update(phi0_rad=nan, dphi_rad=nan, lost_motion_arcmin=nan)
        else:
            clearance = np.asarray(bore_clearance, dtype=float)
            lead, lead_slot, lead_t, lead_doubtful = self._envelope(delta, -1)
            doubtful |= lead_doubtful
            _, _, lead_switch = self._switches(lead, lead_slot, lead_t, -1)
            lag_data = (lag, lag_slot, lag_t, lag_switch)
            lead_data = (lead, lead_slot, lead_t, lead_switch)
            result["lost_motion_arcmin"] = self._lost_motion(clearance, lag_data, lead_data) * ARCMIN_PER_RAD
            phi0, phib = self._backlash(delta, clearance, lag, lag_slot, lag_t)
            result["phi0_rad"], result["dphi_rad"] = phi0, phib - phi0
        # Samples that a poorly fitted contact may carry are solved exactly instead.
        if doubtful.any():
            rows = np.flatnonzero(doubtful)
            designed = drive.designed_bore_clearance
            exact = solve(
                drive,
                delta[rows],
                None if clearance is None else clearance[rows] - designed,
                angles_per_pitch=self.exact_angles_per_pitch,
            )
            for name in result:
                result[name][rows] = getattr(exact, name)
        result["exact_fallback"] = doubtful
        return result

    # ----------------------------------------------------------------- pieces

    def _hermite_pair(self, table, slots, a, t_all, s):
        """Values at both ends of interval ``a → a+1`` for the contacts ``slots`` (per end)."""
        a1 = (a + 1) % self.grid.size
        start = self._at(table, slots[0], a, t_all, s)
        end = self._at(table, slots[1], a1, t_all, s)
        return start, end

    def _slot_of(self, table: _Table, pin: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Slot of ring pin ``pin`` at grid angle ``a`` (−1 if not kept there)."""
        match = table.pin[a] == pin[:, None]
        match &= table.exists_below[a] >= 0
        return np.where(match.any(axis=1), match.argmax(axis=1), -1)

    def _switches(self, envelope, slot, t_all, direction):
        """Fluctuation, extreme λ and switch data from carrier changes on the grid."""
        drive, table = self.drive, self.tables[direction]
        z1, h = drive.z1, self.spacing
        a_count = self.grid.size
        s_idx = np.arange(envelope.shape[0])[:, None]
        a_idx = np.broadcast_to(np.arange(a_count), envelope.shape)
        pin = table.pin[a_idx, slot]
        rate = _horner(table.rate[a_idx, slot], t_all[s_idx, a_idx, slot])
        deviation = np.abs(ratio_deviation(rate, z1)).max(axis=1)
        extreme = (envelope.max(axis=1) if direction > 0 else envelope.min(axis=1))

        nxt = np.roll(pin, -1, axis=1)
        s, a = np.nonzero(pin != nxt)
        a1 = (a + 1) % a_count
        p, q = pin[s, a], nxt[s, a]
        # Each of the two pins at both ends of the interval.
        p0, q1 = slot[s, a], slot[s, a1]
        p1, q0 = self._slot_of(table, p, a1), self._slot_of(table, q, a)
        usable = (p1 >= 0) & (q0 >= 0)
        s, a, a1, p0, p1, q0, q1 = (x[usable] for x in (s, a, a1, p0, p1, q0, q1))
        lp0, rp0, cp0 = self._at(table, p0, a, t_all, s)
        lp1, rp1, cp1 = self._at(table, p1, a1, t_all, s)
        lq0, rq0, cq0 = self._at(table, q0, a, t_all, s)
        lq1, rq1, cq1 = self._at(table, q1, a1, t_all, s)
        # Crossing of the two cubic Hermite curves in u ∈ [0, 1].
        d0, d1 = lp0 - lq0, lp1 - lq1
        m0, m1 = h * (rp0 - rq0), h * (rp1 - rq1)
        u = _hermite_root(d0, d1, m0, m1)
        rp = _hermite(rp0, rp1, h * cp0, h * cp1, u)
        rq = _hermite(rq0, rq1, h * cq0, h * cq1, u)
        at_switch = _hermite(lp0, lp1, h * rp0, h * rp1, u)
        if s.size:
            np.maximum.at(deviation, s, np.maximum(np.abs(ratio_deviation(rp, z1)), np.abs(ratio_deviation(rq, z1))))
            if direction > 0:
                np.maximum.at(extreme, s, at_switch)
            else:
                np.minimum.at(extreme, s, at_switch)
        switch = (s, self.grid[a] + u * h, at_switch)
        return deviation, extreme, switch

    def _smooth_minimum(self, envelope, slot, t_all):
        """Smallest lag over the turn: the grid minimum refined along its carrier."""
        table, h = self.tables[+1], self.spacing
        s = np.arange(envelope.shape[0])
        a = envelope.argmin(axis=1)
        pin = table.pin[a, slot[s, a]]
        best = envelope[s, a].copy()
        for step in (-1, +1):  # the minimum lies on one side of the grid point
            b = (a + step) % self.grid.size
            other = self._slot_of(table, pin, b)
            ok = other >= 0
            l0, r0, _ = self._at(table, slot[s, a], a, t_all, s)
            l1, r1, _ = self._at(table, np.where(ok, other, 0), b, t_all, s)
            lo, hi, rlo, rhi = (l0, l1, r0, r1) if step > 0 else (l1, l0, r1, r0)
            value = _hermite_min(lo, hi, h * rlo, h * rhi)
            best = np.where(ok, np.minimum(best, value), best)
        return best

    def _lost_motion(self, clearance, lag_data, lead_data):
        """Output play, maximum over the grid and the switch points of both envelopes [rad]."""
        drive, z1 = self.drive, self.drive.z1
        lag, lag_slot, lag_t, lag_switch = lag_data
        lead, lead_slot, lead_t, lead_switch = lead_data
        phi = np.broadcast_to(self.grid, lag.shape)

        def play(phi, lag_value, lead_value, clear):
            nominal = -phi / z1
            return _output_range(drive, phi, nominal + lag_value, clear, +1) - _output_range(
                drive, phi, nominal + lead_value, clear, -1
            )

        best = play(phi, lag, lead, clearance).max(axis=1)
        # At a switch of one envelope the other is taken on the nearer grid point's carrier.
        for (s, angle, value), other, other_slot, other_t, direction in (
            (lag_switch, lead, lead_slot, lead_t, -1),
            (lead_switch, lag, lag_slot, lag_t, +1),
        ):
            if s.size == 0:
                continue
            table = self.tables[direction]
            position = angle / self.spacing
            a = np.floor(position).astype(np.int64) % self.grid.size
            a1 = (a + 1) % self.grid.size
            u = position - np.floor(position)
            slot0 = other_slot[s, a]
            pin = table.pin[a, slot0]
            slot1 = self._slot_of(table, pin, a1)
            ok = slot1 >= 0
            l0, r0, _ = self._at(table, slot0, a, other_t, s)
            l1, r1, _ = self._at(table, np.where(ok, slot1, 0), a1, other_t, s)
            h = self.spacing
            interpolated = np.where(ok, _hermite(l0, l1, h * r0, h * r1, u), other[s, a])
            if direction < 0:
                lag_value, lead_value = value, interpolated
            else:
                lag_value, lead_value = interpolated, value
            values = play(angle[:, None], lag_value[:, None], lead_value[:, None], clearance[s])
            np.maximum.at(best, s, values[:, 0])
        return best

    def _backlash(self, delta, clearance, lag, lag_slot, lag_t):
        """φ0 and the input angle of the first bore contact, along the interpolated lag."""
        drive, z1, e, h = self.drive, self.drive.z1, self.drive.eccentricity, self.spacing
        table = self.tables[+1]
        out = drive.output
        bores = out.bolt_circle_diameter / 2 * np.exp(1j * out.bore_angles)
        s_all = np.arange(lag.shape[0])

        def lag_at(s, position):
            """Interpolated lag envelope at fractional grid position (min of the two end carriers)."""
            a = np.floor(position).astype(np.int64) % self.grid.size
            u = position - np.floor(position)
            a1 = (a + 1) % self.grid.size
            values = []
            for end in (a, a1):
                slot = lag_slot[s, end]
                pin = table.pin[end, slot]
                s0 = self._slot_of(table, pin, a)
                s1 = self._slot_of(table, pin, a1)
                ok = (s0 >= 0) & (s1 >= 0)
                l0, r0, _ = self._at(table, np.where(ok, s0, 0), a, lag_t, s)
                l1, r1, _ = self._at(table, np.where(ok, s1, 0), a1, lag_t, s)
                values.append(np.where(ok, _hermite(l0, l1, h * r0, h * r1, u), np.inf))
            return np.minimum(*values)

        def bisect(f, lo, hi):
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                positive = f(mid) > 0
                lo, hi = np.where(positive, lo, mid), np.where(positive, mid, hi)
            return 0.5 * (lo + hi)

        # Phase A: first grid interval where λ(φ1) − φ1/z1 turns negative.
        f_grid = lag - self.grid / z1
        first = np.argmax(f_grid < 0, axis=1)
        zero = delta.max(axis=1) == 0
        lo = np.maximum(first - 1, 0).astype(float)
        phi0_pos = bisect(lambda x: -(lag_at(s_all, x) - x * h / z1), lo, lo + 1.0)
        phi0 = np.where(zero, 0.0, phi0_pos * h)

        def gap(s, position):
            phi = position * h
            disc = lag_at(s, position) - phi / z1
            centre = e * np.exp(1j * phi)[:, None]
            distance = np.abs(centre + (np.exp(1j * disc)[:, None] - 1.0) * bores)
            return (distance - e - clearance[s]).max(axis=1)

        # Phase B: march grid intervals from φ0 until a bore closes.
        position = phi0 / h
        start = position.copy()
        closed = clearance.min(axis=1) == 0
        for _ in range(self.grid.size - 2):
            nxt = np.floor(position) + 1
            g = gap(s_all, nxt)
            crossed = (g >= 0) | closed
            if crossed.all():
                break
            position = np.where(crossed, position, nxt)
        lo = np.maximum(position, start)
        hi = np.floor(lo) + 1
        phib = bisect(lambda x: gap(s_all, x), lo, hi) * h
        return phi0, np.where(closed, phi0, phib)


def _hermite(y0, y1, m0, m1, u):
    """Cubic Hermite interpolation on ``u ∈ [0, 1]`` with end slopes ``m`` (per unit u)."""
    u2, u3 = u * u, u * u * u
    return (2 * u3 - 3 * u2 + 1) * y0 + (u3 - 2 * u2 + u) * m0 + (-2 * u3 + 3 * u2) * y1 + (u3 - u2) * m1


def _hermite_root(y0, y1, m0, m1):
    """Root in [0, 1] of the Hermite cubic with ``y0 <= 0 <= y1`` (or the reverse), by bisection."""
    lo, hi = np.zeros_like(y0), np.ones_like(y0)
    sign = np.where(y0 <= 0, 1.0, -1.0)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        positive = sign * _hermite(y0, y1, m0, m1, mid) > 0
        lo, hi = np.where(positive, lo, mid), np.where(positive, mid, hi)
    return 0.5 * (lo + hi)


def _hermite_min(y0, y1, m0, m1):
    """Smallest value of the Hermite cubic on [0, 1]."""
    # Derivative: a u² + b u + c.
    a = 6 * y0 + 3 * m0 - 6 * y1 + 3 * m1
    b = -6 * y0 - 4 * m0 + 6 * y1 - 2 * m1
    c = m0
    best = np.minimum(y0, y1)
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = np.sqrt(np.maximum(b * b - 4 * a * c, 0.0))
        for root in ((-b + disc) / (2 * a), (-b - disc) / (2 * a), -c / b):
            inside = np.isfinite(root) & (root > 0) & (root < 1)
            value = _hermite(y0, y1, m0, m1, np.where(inside, root, 0.0))
            best = np.where(inside, np.minimum(best, value), best)
    return best
