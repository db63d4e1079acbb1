"""The exact tooth contact of one ring pin, compiled (docs/model.md §3.1–3.2).

With the eccentric at ``φ1`` the disc can only turn about its own centre ``O2``, so in
the disc frame ring pin ``k`` moves on a circle of radius ``ρ_k = |P_k − O2|``. It
touches the disc where that circle meets the actual pin-centre curve
``Γ(θ) = C(θ) − δ n(θ)`` (the seed's eq. 1): the root of ``|Γ(θ)|² − ρ_k²`` on one flank,
found by Newton from the nominal contact, safeguarded by bisection inside the flank
(Numerical Recipes' ``rtsafe``). The disc rotation from nominal at contact,
``λ = φ2 + φ1/z1``, follows from the polar angles, and ``dλ/dφ1`` in closed form by
implicit differentiation.

This is the model's contact, the one definition both solvers use: the exact solver
(:mod:`montecarlo.model.kinematics`) calls it at every grid angle and pin, the fast path's
tables are fitted to it. What the run-time audit checks is everything built on top of
it in the fast path (tables, interpolation, pruning, switch logic), against the exact
solver's direct solve; the contact itself is checked against the seed's published
tables (``montecarlo reproduce``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..numerics.roots import safeguarded_step

_NEWTON_STEP = 1e-10  # [rad] a plain Newton step this small: the next is below 1e-18
_BRACKET_TOL = 1e-13  # [rad] of the contact parameter; λ is then exact to ~1e-14 rad


@njit(cache=True)
def curve(n, r, e, theta, delta):
    """Actual pin-centre curve ``Γ = C − δ n`` and ``dΓ/dθ`` as (x, y) pairs.

    ``C(θ) = R e^{iθ} − e e^{iNθ}``, ``n = −i C'/|C'|`` the outward unit normal,
    ``δ`` the inward normal offset [mm] (docs/model.md §2.2).
    """
    ca, sa = r * math.cos(theta), r * math.sin(theta)
    cb, sb = e * math.cos(n * theta), e * math.sin(n * theta)
    dx, dy = -(sa - n * sb), ca - n * cb  # i (a − N b)
    ddx, ddy = -(ca - n * n * cb), -(sa - n * n * sb)
    speed = math.sqrt(dx * dx + dy * dy)
    along = (dx * ddx + dy * ddy) / speed**3
    ux, uy = ddx / speed - dx * along, ddy / speed - dy * along
    # n = −i dC/|dC|, dn/dθ = −i (ddC/|dC| − dC (dC·ddC)/|dC|³)
    return ca - cb - delta * dy / speed, sa - sb + delta * dx / speed, dx - delta * uy, dy + delta * ux


@njit(cache=True)
def flank(z1, n, r, e, direction, phi, pin, delta, start=np.nan):
    """First contact of ring pin ``pin`` when the disc turns from its nominal angle.

    Parameters
    ----------
    z1, n : float
        Lobes and ring pins.
    r, e : float
        Pin-circle radius ``R`` and eccentricity ``e`` [mm].
    direction : {+1, -1}
        +1 the lag direction (the falling flank of the lobe before the pin's valley),
        −1 the lead direction (the rising flank of the lobe after it).
    phi : float
        Input angle ``φ1`` [rad].
    pin : int
        Ring pin ``k``, at ``2πk/N``.
    delta : float
        Profile error of the touched lobe [mm] (:func:`lobe`).
    start : float
        A curve parameter to start Newton from (a nearby angle's ``θ``), or NaN.

    Returns
    -------
    rotation, rate : float
        ``λ`` at contact [rad] (``direction·∞`` where the pin cannot touch the flank, past
        a lobe tip) and ``dλ/dφ1`` [-] (0 there).
    exists : bool
    theta, dtheta : float
        The contact's curve parameter [rad] and ``dθ/dφ1`` [-] (a start for the next angle).
    """
    pin_angle = 2.0 * math.pi * pin / n
    px, py = r * math.cos(pin_angle), r * math.sin(pin_angle)
    return solve(z1, n, r, e, direction, phi, pin, delta, start, math.cos(phi), math.sin(phi), px, py,
                 math.cos(phi / z1), math.sin(phi / z1), e, True, pin_angle + phi / z1)  # fmt: skip


@njit(cache=True)
def placed(r, n, pin, radial, tangential):
    """Centre of ring pin ``pin`` moved ``radial`` out and ``tangential`` on (counter-
    clockwise) from its place on the pin circle [mm], as (x, y)."""
    angle = 2.0 * math.pi * pin / n
    c, s = math.cos(angle), math.sin(angle)
    return (r + radial) * c - tangential * s, (r + radial) * s + tangential * c


@njit(cache=True)
def inward(radial, tangential, shift, e, rp):
    """How much nearer the disc's profile a ring pin moved ``radial`` out and ``tangential``
    on can come than at its place, with the disc's centre ``shift`` off [mm]: its contact then
    lies above the designed pin's at ``δ −`` this (docs/model.md §7.2, "Places").

    At most ``|u| ≤ √(radial² + tangential²) + |shift|``, the pin's move relative to the
    disc's centre. Less for a pin moved out: the disc's material lies within ``R + e − rp`` of
    the disc's centre (a pin-sized circle about each point of it lies inside the pin-centre
    curve, ``|C| ≤ R + e``), within ``R + 2e − rp + |shift|`` of the input axis; where that is
    at most ``R``, a point of the pin that is material lies on its inner side (``m·r̂ ≤ 0``,
    ``m`` from the pin's centre), so the move comes nearer by ``u·m ≤ |tangential| + |shift|``
    alone, and the point lies within ``r + |tangential| + |shift| + |u|²/(2r)`` of the pin's
    place, ``r`` the pin's own radius: taken here as at least ``rp/2``, which any pin the model
    takes is (its shortfall is micrometres)."""
    size = math.sqrt(radial * radial + tangential * tangential) + abs(shift)
    if radial < 0.0 or 2.0 * e + abs(shift) > rp:
        return size
    return min(size, abs(tangential) + abs(shift) + size * size / rp)


@njit(cache=True)
def flank_at(z1, n, r, e, direction, phi, pin, lobes, shortfall, radial, tangential, centre, turn=0.0, start=np.nan):
    """:func:`flank` of a pin off its place (:func:`placed`) with the disc's centre at
    ``centre`` from the input axis (the as-built eccentricity) [mm]; the disc's profile is
    the designed one, of ``r`` and ``e``. ``lobes``: every lobe's profile error ``(z1,)``,
    ``shortfall`` the pin's radius shortfall [mm]: the valley the pin sits in, with the disc
    turned by ``turn`` (:func:`ring_turn`), decides the lobe it meets (:func:`placed_valley`).
    Also returns that lobe."""
    if radial == 0.0 and tangential == 0.0 and centre == e:  # as designed
        met = lobe(z1, n, direction, phi, pin)
        return flank(z1, n, r, e, direction, phi, pin, lobes[met] + shortfall, start), met
    px, py = placed(r, n, pin, radial, tangential)
    c, s, ct, st = math.cos(phi), math.sin(phi), math.cos(phi / z1), math.sin(phi / z1)
    return placed_valley(z1, n, r, e, direction, phi, pin, lobes, shortfall, px, py, centre, start, c, s, ct, st, turn)


@njit(cache=True)
def lobe_in(z1, direction, valley):
    """The lobe whose flank a pin in ``valley`` touches (:func:`lobe`)."""
    z = int(z1)
    return int((valley - 1) % z) if direction > 0 else int(valley % z)


@njit(cache=True)
def placed_valley(z1, n, r, e, direction, phi, pin, lobes, shortfall, px, py, centre, start, c, s, ct, st, turn):
    """The contact of a pin off its place in the valley it sits in: the valley whose lobe
    tips either side bound the pin's polar angle in the disc's frame (at a tip the curve's
    parameter is its polar angle), with the disc turned by ``turn`` from its nominal angle,
    the ring's own turn (:func:`ring_turn`). Near a lobe tip a pin's side of the tip, and so
    the flank it meets, is decided by where the disc is; a ring turned as a whole turns the
    disc with it. Returns :func:`solve`'s result and the lobe met."""
    step = 2.0 * math.pi / z1
    chi = math.atan2(py - centre * s, px - centre * c) + phi / z1 - turn
    designed_angle = 2.0 * math.pi * pin / n + phi / z1
    chi += 2.0 * math.pi * round((designed_angle - chi) / (2.0 * math.pi))  # the same turn as the designed pin
    valley = round(chi / step)
    nominal = designed_angle + (valley - round(designed_angle / step)) * step
    lobe = lobe_in(z1, direction, valley)
    result = solve(z1, n, r, e, direction, phi, pin, lobes[lobe] + shortfall, start, c, s, px, py, ct, st, centre,
                   False, nominal)  # fmt: skip
    return result, lobe


@njit(cache=True)
def ring_turn(z1, r, tangential):
    """The disc's turn from its nominal angle that the ring pins' mean tangential place
    makes (the ring turned as a whole by ``mean/R``: ``λ = (mean/R)·(1 + 1/z1)``) [rad]."""
    return np.mean(tangential) / r * (1.0 + 1.0 / z1) if tangential.size else 0.0


@njit(cache=True)
def solve(z1, n, r, e, direction, phi, pin, delta, start, cos_phi, sin_phi, px, py, cos_turn, sin_turn, centre,
          designed, nominal):  # fmt: skip
    """:func:`flank` with the cosines and sines of ``φ1`` and ``φ1/z1`` given (shared by
    every pin at one angle, or every angle of one pin), the pin's centre ``(px, py)`` and
    the disc centre's distance from the input axis ``centre`` [mm] (``r`` and ``e`` are the
    profile's); ``designed``: both where the drive's geometry puts them. ``nominal``: the
    curve parameter the pin sits at with the disc at its nominal angle (``2πk/N + φ1/z1``
    for a designed pin), whose nearest root is its valley."""
    valley = round(nominal * z1 / (2.0 * math.pi))
    offset = nominal - 2.0 * math.pi * valley / z1
    root = 2.0 * math.pi * valley / z1
    half = math.pi / z1
    if direction > 0:
        lo, hi, theta = root - half, root, root - abs(offset)
    else:
        lo, hi, theta = root, root + half, root + abs(offset)
    own = offset < 0.0 if direction > 0 else offset > 0.0
    if own and delta == 0.0 and designed:  # the conjugate contact, λ ≡ 0 exactly (a 0/0 quotient near roots)
        return 0.0, 0.0, True, theta, 1.0 / z1
    cx, cy = centre * cos_phi, centre * sin_phi
    vx, vy = px - cx, py - cy  # P_k − O2
    rho2 = vx * vx + vy * vy
    # Plain Newton first: |Γ| is monotone along a flank, so a root inside it is the contact.
    guess = start if lo <= start <= hi else theta
    for _ in range(8):
        gx, gy, dgx, dgy = curve(n, r, e, guess, delta)
        df = 2.0 * (gx * dgx + gy * dgy)
        if df == 0.0:
            break
        step = (gx * gx + gy * gy - rho2) / df
        guess -= step
        if not lo <= guess <= hi:
            break
        if abs(step) <= _NEWTON_STEP:
            return _at(z1, n, r, e, guess, delta, vx, vy, cx, cy, rho2, cos_turn, sin_turn)
    # Safeguarded: does the flank reach the pin at all, then Newton with bisection.
    gx, gy, _, _ = curve(n, r, e, lo, delta)
    f_lo = gx * gx + gy * gy - rho2
    gx, gy, _, _ = curve(n, r, e, hi, delta)
    f_hi = gx * gx + gy * gy - rho2
    if f_lo * f_hi > 0.0:
        return direction * np.inf, 0.0, False, theta, 0.0
    if f_lo == 0.0:
        theta = lo
    elif f_hi == 0.0:
        theta = hi
    else:
        xl, xh = (lo, hi) if f_lo < 0.0 else (hi, lo)  # f(xl) < 0 < f(xh)
        previous = hi - lo
        for _ in range(200):
            gx, gy, dgx, dgy = curve(n, r, e, theta, delta)
            f = gx * gx + gy * gy - rho2
            df = 2.0 * (gx * dgx + gy * dgy)
            theta, xl, xh, previous, _ = safeguarded_step(theta, f, df, xl, xh, previous)
            if previous <= _BRACKET_TOL or abs(xh - xl) <= _BRACKET_TOL or f == 0.0:
                break
    return _at(z1, n, r, e, theta, delta, vx, vy, cx, cy, rho2, cos_turn, sin_turn)


@njit(cache=True)
def _at(z1, n, r, e, theta, delta, vx, vy, cx, cy, rho2, c, s):
    """``λ`` and ``dλ/dφ1`` of the contact at curve parameter ``theta`` (``c``, ``s``: the
    cosine and sine of ``φ1/z1``)."""
    gx, gy, dgx, dgy = curve(n, r, e, theta, delta)
    px, py = vx * gx + vy * gy, vy * gx - vx * gy  # v · conj(Γ)
    rotation = math.atan2(px * s + py * c, px * c - py * s)  # angle(v · conj(Γ) · e^{iφ/z1})
    dvx, dvy = cy, -cx  # dv/dφ1 = −i · centre
    denominator = gx * dgx + gy * dgy
    dtheta = (vx * dvx + vy * dvy) / denominator if denominator != 0.0 else 1.0 / z1
    rate = (vx * dvy - vy * dvx) / rho2 - (gx * dgy - gy * dgx) / (gx * gx + gy * gy) * dtheta + 1.0 / z1
    return rotation, rate, True, theta, dtheta


@njit(cache=True)
def lobe(z1, n, direction, phi, pin):
    """Lobe whose flank ring pin ``pin`` touches when the disc turns in ``direction``.

    The pin sits in the valley around its nearest root; the falling flank of the lobe
    before that root blocks the lag direction (+1), the rising flank of the lobe after
    it the lead direction (−1) (docs/model.md §2.1 lobe numbering).
    """
    return lobe_in(z1, direction, round((2.0 * math.pi * pin / n + phi / z1) * z1 / (2.0 * math.pi)))


@njit(cache=True)
def flanks(z1, n, r, e, direction, phi, pin, delta, rotation, rate):
    """:func:`flank` over flat arrays ``phi``, ``pin``, ``delta`` into ``rotation``, ``rate``."""
    for i in range(phi.size):
        rotation[i], rate[i], _, _, _ = flank(z1, n, r, e, direction, phi[i], pin[i], delta[i])


@njit(cache=True)
def placed_flanks(z1, n, r, e, direction, phi, pin, case, rows, rotation, rate):
    """:func:`flank_at` over flat arrays ``phi``, ``pin`` and ``case`` (a row of ``rows``,
    :func:`envelope`'s wide layout) into ``rotation``, ``rate``."""
    lobes, pins = int(z1), int(n)
    turns = np.empty(rows.shape[0])  # each row's ring turn, once
    for c in range(rows.shape[0]):
        turns[c] = ring_turn(z1, r, rows[c, lobes + 2 * pins : lobes + 3 * pins])
    for i in range(phi.size):
        row = rows[case[i]]
        k = pin[i]
        result, _ = flank_at(z1, n, r, e, direction, phi[i], k, row[:lobes], row[lobes + k], row[lobes + pins + k],
                             row[lobes + 2 * pins + k], e + row[lobes + 3 * pins], turns[case[i]])  # fmt: skip
        rotation[i], rate[i] = result[0], result[1]


@njit(cache=True, nogil=True)
def envelope(z1, n, r, e, direction, angles, profile_error, rotation, rate, carrier, first, last):
    """The first contact over all ring pins at every input angle of cases ``first .. last − 1``.

    ``angles`` ``(S, A)`` [rad], ascending in each case, ``profile_error`` ``(S, z1 + N)``
    [mm]: each lobe's profile error, then each ring pin's radius shortfall, which pin ``k``
    meets on lobe ``j`` as their sum; or ``(S, z1 + 3N + 1)``, then also each pin's radial
    and tangential displacement and the eccentricity's error
    (:func:`montecarlo.model.envelope.case_errors`); into ``rotation``, ``rate`` and
    ``carrier`` ``(S, A)``: the smallest ``λ`` (lag, ``direction`` +1) or the largest
    (lead, −1) over the pins, its ``dλ/dφ1`` and its pin
    (the lowest-numbered of equal ones). Each pin's contact starts Newton from the
    previous angle's, moved along ``dθ/dφ1``. Without the GIL: threads take slices of
    cases (:func:`montecarlo.numerics.threads.in_slices`).
    """
    count = angles.shape[1]
    pins = int(n)
    lobes = int(z1)
    placing = profile_error.shape[1] > lobes + pins
    trig = np.empty((count, 4))
    for s in range(first, last):
        centre = e + profile_error[s, lobes + 3 * pins] if placing else e
        turn = ring_turn(z1, r, profile_error[s, lobes + 2 * pins : lobes + 3 * pins]) if placing else 0.0
        for a in range(count):
            rotation[s, a], rate[s, a], carrier[s, a] = direction * np.inf, 0.0, 0
            phi = angles[s, a]
            trig[a, 0], trig[a, 1] = math.cos(phi), math.sin(phi)
            trig[a, 2], trig[a, 3] = math.cos(phi / z1), math.sin(phi / z1)
        for k in range(pins):
            radial = profile_error[s, lobes + pins + k] if placing else 0.0
            tangential = profile_error[s, lobes + 2 * pins + k] if placing else 0.0
            px, py = placed(r, n, k, radial, tangential)
            designed = radial == 0.0 and tangential == 0.0 and centre == e
            theta, slope, previous = np.nan, 0.0, np.nan
            value, value_rate = np.inf, 0.0
            for a in range(count):
                phi = angles[s, a]
                if phi != previous:  # a repeated angle (a grid padded to one length) is solved once
                    start = theta + slope * (phi - previous)
                    if designed:
                        delta = profile_error[s, lobe(z1, n, direction, phi, k)] + profile_error[s, lobes + k]
                        value, value_rate, exists, theta, slope = solve(
                            z1, n, r, e, direction, phi, k, delta, start, trig[a, 0], trig[a, 1], px, py,
                            trig[a, 2], trig[a, 3], centre, True, 2.0 * math.pi * k / n + phi / z1,
                        )  # fmt: skip
                    else:
                        (value, value_rate, exists, theta, slope), _ = placed_valley(
                            z1, n, r, e, direction, phi, k, profile_error[s, :lobes], profile_error[s, lobes + k],
                            px, py, centre, start, trig[a, 0], trig[a, 1], trig[a, 2], trig[a, 3], turn,
                        )  # fmt: skip
                    previous = phi
                    if not exists:
                        theta = np.nan
                if direction * (value - rotation[s, a]) < 0.0:
                    rotation[s, a], rate[s, a], carrier[s, a] = value, value_rate, k
