"""Compiled kernels of the fast path: one sample at a time, the samples in parallel.

:class:`montecarlo.fast.solver.FastSolver` tabulates every ring pin's contact
on a fine grid of input angles; these kernels evaluate a sample against those tables.
Both turning directions are written as a smallest-value envelope: the lead direction's
tables hold ``μ = −λ``, so in either direction ``μ`` grows with the lobe's profile error.

Per sample:

1. **Envelope.** The grid is cut into blocks of one pitch. For each block and each
   contact in it, bounds of ``μ`` over the block's grid points are tabulated at
   ``LEVELS + 1`` profile-error levels; as ``μ`` grows with the error, the levels either
   side of a lobe's error bound its ``μ`` from below and above. Only the contacts whose
   lower bound is under the block's smallest upper bound can carry, and only those are
   evaluated (a polynomial in the lobe's error) at the block's grid points: 1.3 on
   average of some twenty-five for the Table 1 drive.
2. **Switches.** Where the carrier changes between grid points, the switch is solved
   with exact contacts (Newton on ``μ_p − μ_q`` from the crossing of the two pins' quintic
   Hermite interpolants, safeguarded by bisection, which alone handles a contact that
   appears or vanishes at a lobe tip: :func:`montecarlo.numerics.roots.safeguarded_step`).
   Every other contact that could carry at the switch is checked there; if one does,
   the interval is split and solved again.
3. **Figures.** The lag (driving) envelope over the whole turn gives the fluctuation
   (the carriers' rates at the grid points and both one-sided rates at every switch),
   the transmission error, and ``φ0`` and ``Δφ`` (bracketed roots along its interpolant,
   :func:`montecarlo.numerics.roots.illinois_step`).
   Lost motion is the largest output play over the turn; the lead envelope is computed
   only in the blocks that can hold it (:func:`_lost_motion`).

A sample the tables cannot vouch for (no carrier, a poorly fitted carrier, a switch
that does not converge, too many nested carriers) is flagged with its reason; the
caller solves it with the exact solver.

Shared with the exact solver, because the two must agree on them: the exact contact
(:func:`montecarlo.model.contact.flank`, used for every switch) and the step rules of
the root finders and the golden section (:mod:`montecarlo.numerics.roots`). Independent
of it, so that the run-time audit compares two computations: the tabulated contacts,
the grid, the envelopes and the search for the largest play.

Numba passes every array argument with its reference count, which costs more than the
arithmetic of a small helper; so the tables are packed into a few arrays, and the hot
helpers take the geometry as a tuple of floats (:func:`_geometry`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from ..model import contact
from ..numerics import roots

LEVELS = 64  # profile-error (and clearance) levels of the block bounds
UNBOUNDED = LEVELS + 1  # the bounds' last level: no bound (−∞ from below, +∞ from above)
BLOCK_STEPS = 16  # grid steps per block
MAX_SWITCHES = 256  # per sample and direction (the Table 1 drive has about 6)
HIDDEN_PINS = 2  # pins carrying strictly inside one grid interval, per interval and direction
# Arguments that are constants at a call site are passed as these run-time values: numba
# compiles a function once more for every literal 0, 1 or True it is called with.
LAG, LEAD = np.int64(0), np.int64(1)  # directions (index 0 and 1 of the tables)
FIRST, LAST = np.int64(0), np.int64(-1)  # the first point, every point
TRUE = np.bool_(True)
ROW_PINS = 2 + HIDDEN_PINS  # carriers of one interval: its two ends and the hidden ones
ROOT_STEPS = 3.0  # a contact is interpolated where x is at least this many steps of u (see _interpolable)
MARGIN = 2e-4  # relative slack of the block bounds (the fits' own accuracy is 1e-4)
TURN = 2.0 * math.pi  # every figure is over one input turn, [0, 2π] (the grid reaches half a step beyond)
_GOLDEN_TOL = 1e-7  # [rad] input angle of a lost-motion peak
_KINK_TOL = 1e-13  # [rad] input angle of a kink where the binding bore changes (sides as steep as a square root)
_RATE_STEP = 1e-6  # [rad] central difference of a placed pin's exact rate (the tables' own, solver._RATE_STEP)

# A contact's row in the packed table: x = sqrt(ALPHA + BETA δ), the polynomials are in
# v = (x − LOW)·SCALE, then ring pin, lobe, trusted flag and the three polynomials'
# coefficients (highest power first).
ALPHA, BETA, LOW, SCALE, PIN, LOBE, TRUSTED, ROTATION = range(8)
TERMS = 9  # coefficients of each polynomial (its degree plus one)
RATE, CURVATURE = ROTATION + TERMS, ROTATION + 2 * TERMS

# Status of a sample (the kernel's last output column).
OK, NO_CARRIER, UNTRUSTED, JUMP, HIDDEN, OVERFLOW, CROWDED = 0, 1, 2, 3, 4, 5, 6
STATUS = {NO_CARRIER: "no carrier", UNTRUSTED: "untrusted carrier", JUMP: "switch did not settle",
          HIDDEN: "nested carriers", OVERFLOW: "too many switches",
          CROWDED: "parts off their places may not fit"}  # fmt: skip
ROOM = 1e-9  # [rad] a play this far below zero is round-off (montecarlo.model.places.ROOM); further, parts jam


# The sample a kernel works on (``delta`` below), one array: row k < N ring pin k, the
# offset it meets on each lobe (its first z1 columns), then its places; rows N .. N + N_cs − 1
# the bores' and output pins' places; the last row the sample's own numbers, with the
# drive's that the helpers reading it need. A pin or bore with a place bound of 0 is as
# designed and goes through the tables; the others through exact contacts.
# After a pin's z1 offsets: its centre as placed (x, y) [mm], the bound |w| on how far it sits
# off its place relative to the disc's centre [mm], per direction its last exact contact
# (θ, dθ/dφ1 and φ1, a start for the next), and how much nearer the profile it can come
# (:func:`montecarlo.model.contact.inward`, at most |w|): its lower bounds' offset δ − this.
PIN_X, PIN_Y, PLACE_BOUND, LAST_THETA, LAST_SLOPE, LAST_ANGLE = range(6)  # then the lead's three
PLACE_INWARD = 9
TRAILING = 10  # columns after a pin's offsets
BORE_RADIAL, BORE_TANGENTIAL, PIN_RADIAL, PIN_TANGENTIAL, BORE_BOUND, BORE_COS, BORE_SIN = range(7)  # a bore's row
# The last row: the as-built eccentricity, the ring's turn, the grid step, the drive's numbers
# the helpers need, and the largest place bound of the bores and of the ring pins (0: in place).
CENTRE, RING_TURN, STEP, Z1, PINS, RADIUS, ECCENTRICITY, BOLT_RADIUS, BORES_MOVED, RING_MOVED = range(10)


class Tables(NamedTuple):
    """A drive's tabulated contacts, both directions stacked (index 0 lag, 1 lead)."""

    contacts: np.ndarray  # (2, A, K, 7 + 3·TERMS): ALPHA .. TRUSTED, then μ, x·rate, x³·curvature
    slot_of: np.ndarray  # (2, A, N): slot of each ring pin, −1 where it cannot carry
    entities: np.ndarray  # (2, B, E, 2 + steps + 1): pin, lobe, slot at each point of the block or −1
    entity_count: np.ndarray  # (2, B)
    bounds: (
        np.ndarray
    )  # (2, B, E, LEVELS + 2, 2): μ over the block above [0] for δ >= level, below [1] for δ <= level; UNBOUNDED
    grid: np.ndarray  # (spacing, count, blocks, steps, limit)
    geometry: np.ndarray  # (z1, N, R, e, ε = e / bolt radius, bolt radius, pin radius)
    bore_angles: np.ndarray  # (2, N_cs): cos and sin of each bore's angle in the disc frame
    pairs: np.ndarray  # (P, 2): every (ring pin, lobe) the entities meet


class BoreTables(NamedTuple):
    """The output mechanism's geometry on the grid, for the lost motion."""

    geometry: np.ndarray  # (A, N_cs, 6): m, dm/dw, d²m/dw², g, dg/dw, d²g/dw² at λ = 0
    clearance: np.ndarray  # (low, step): clearance levels low + L·step [mm], L = 0 .. LEVELS
    bounds: np.ndarray  # (B, N_cs, LEVELS + 1, 4): low and high of m + half, of m − half


# --------------------------------------------------------------------------- tables


@njit(cache=True)
def _geometry(tables):
    g = tables.geometry
    return (g[0], g[1], g[2], g[3], g[4], g[5])


@njit(cache=True)
def _three(contacts, d, a, k, delta):
    """``μ``, ``dμ/dφ1`` and ``d²μ/dφ1²`` of slot ``k`` at grid point ``a``; trusted flag."""
    row = contacts[d, a, k]
    square = row[ALPHA] + row[BETA] * delta
    if square <= 0.0:
        return np.inf, 0.0, 0.0, False
    x = math.sqrt(square)
    v = (x - row[LOW]) * row[SCALE]
    mu = row[ROTATION]
    rate = row[RATE]
    curvature = row[CURVATURE]
    for i in range(1, TERMS):
        mu = mu * v + row[ROTATION + i]
        rate = rate * v + row[RATE + i]
        curvature = curvature * v + row[CURVATURE + i]
    return mu, rate / x, curvature / (x * x * x), row[TRUSTED] > 0.0


@njit(cache=True)
def _moved(delta, pin):
    """Whether ring pin ``pin`` is off its place relative to the disc's centre (its own place
    or the eccentric's): then its contacts are exact, not tabulated."""
    return delta[pin, delta.shape[1] - TRAILING + PLACE_BOUND] > 0.0


@njit(cache=True)
def _placed_contact(delta, d, phi, pin, start):
    """The exact contact of ring pin ``pin`` off its place at ``phi``, as ``μ``
    (:func:`montecarlo.model.contact.placed_valley`, the exact solver's): ``μ``, ``dμ/dφ1``,
    exists, the curve parameter ``θ`` and the lobe it meets."""
    sample = delta[delta.shape[0] - 1]
    z1, n, r = sample[Z1], sample[PINS], sample[RADIUS]
    z = int(z1)
    row = delta[pin]
    last = delta.shape[1] - TRAILING + LAST_THETA + 3 * d
    if math.isnan(start) and abs(phi - row[last + 2]) <= 2.0 * sample[STEP]:  # the last contact's, moved on
        start = row[last] + row[last + 1] * (phi - row[last + 2])
    places = delta.shape[1] - TRAILING
    direction = 1 if d == 0 else -1
    result, lobe = contact.placed_valley(
        z1, n, r, sample[ECCENTRICITY], direction, phi, pin, row[:z], 0.0, row[places + PIN_X], row[places + PIN_Y],
        sample[CENTRE], start, math.cos(phi), math.sin(phi), math.cos(phi / z1), math.sin(phi / z1), sample[RING_TURN],
    )  # fmt: skip
    if result[2]:
        row[last], row[last + 1], row[last + 2] = result[3], result[4], phi
    return direction * result[0], direction * result[1], result[2], result[3], lobe


@njit(cache=True)
def _placed_three(delta, d, a, pin, lobe):
    """``μ``, ``dμ/dφ1`` and ``d²μ/dφ1²`` (a central difference of the exact rate, as the
    tables are fitted) of ring pin ``pin`` off its place at grid point ``a``; whether it
    touches lobe ``lobe`` there, as the tables have it."""
    h = delta[delta.shape[0] - 1, STEP]
    phi = (a - 0.5) * h
    mu, rate, exists, theta, met = _placed_contact(delta, d, phi, pin, np.nan)
    ahead = _placed_contact(delta, d, phi + _RATE_STEP, pin, theta)
    behind = _placed_contact(delta, d, phi - _RATE_STEP, pin, theta)
    curvature = (ahead[1] - behind[1]) / (2.0 * _RATE_STEP)
    ok = exists and ahead[2] and behind[2] and met == lobe and ahead[4] == lobe and behind[4] == lobe
    return mu, rate, curvature, ok


@njit(cache=True)
def _tabulated(contacts, d, a, k, offset):
    """``μ`` of slot ``k`` at grid point ``a`` for ``offset`` from the tables (∞ where the
    contact does not exist), its ``x`` and ``v``."""
    square = contacts[d, a, k, ALPHA] + contacts[d, a, k, BETA] * offset
    if square < 0.0:
        return np.inf, -1.0, 0.0
    x = math.sqrt(square)
    v = (x - contacts[d, a, k, LOW]) * contacts[d, a, k, SCALE]
    mu = contacts[d, a, k, ROTATION]
    for j in range(1, TERMS):
        mu = mu * v + contacts[d, a, k, ROTATION + j]
    return mu, x, v


@njit(cache=True)
def _pin_ends(contacts, slot_of, d, a, pin, delta):
    """Value, rate, rate derivative of ring pin ``pin`` at grid points ``a`` and ``a + 1``; ok."""
    k0 = slot_of[d, a, pin]
    k1 = slot_of[d, a + 1, pin]
    if k0 < 0 or k1 < 0:
        return np.inf, 0.0, 0.0, np.inf, 0.0, 0.0, False
    lobe = int(contacts[d, a, k0, LOBE])
    if int(contacts[d, a + 1, k1, LOBE]) != lobe:
        return np.inf, 0.0, 0.0, np.inf, 0.0, 0.0, False
    if _moved(delta, pin):
        y0, r0, c0, ok0 = _placed_three(delta, d, a, pin, lobe)
        y1, r1, c1, ok1 = _placed_three(delta, d, a + 1, pin, lobe)
        return y0, r0, c0, y1, r1, c1, ok0 and ok1
    y0, r0, c0, ok0 = _three(contacts, d, a, k0, delta[pin, lobe])
    y1, r1, c1, ok1 = _three(contacts, d, a + 1, k1, delta[pin, lobe])
    return y0, r0, c0, y1, r1, c1, ok0 and ok1


@njit(cache=True)
def _quintic(y0, m0, c0, y1, m1, c1, u):
    """Quintic Hermite on [0, 1]: values, slopes and second derivatives (per unit of u)."""
    u2 = u * u
    u3 = u2 * u
    u4 = u3 * u
    u5 = u4 * u
    h00 = 1.0 - 10.0 * u3 + 15.0 * u4 - 6.0 * u5
    h10 = u - 6.0 * u3 + 8.0 * u4 - 3.0 * u5
    h20 = 0.5 * (u2 - 3.0 * u3 + 3.0 * u4 - u5)
    h01 = 10.0 * u3 - 15.0 * u4 + 6.0 * u5
    h11 = -4.0 * u3 + 7.0 * u4 - 3.0 * u5
    h21 = 0.5 * (u3 - 2.0 * u4 + u5)
    return y0 * h00 + m0 * h10 + c0 * h20 + y1 * h01 + m1 * h11 + c1 * h21


@njit(cache=True)
def _deviation(rate, z1):
    """``|i/i0 − 1|`` from the true ``dλ/dφ1`` (inf where the disc stops or turns back)."""
    if z1 * rate >= 1.0:
        return np.inf
    return abs(1.0 / (1.0 - z1 * rate) - 1.0)


@njit(cache=True)
def _fill(contacts, slot_of, d, slot, hidden, delta, a, h, z1, row):
    """The carriers of grid interval ``a`` into ``row`` ``(ROW_PINS, 8)``: its two end
    carriers and the pins :func:`_switches` found carrying inside it (``hidden[d, a]``),
    each with its Hermite data (values, slopes and second derivatives per unit of the
    interval), whether it can be interpolated, and the ring pin (−1: none, or not
    computed). A contact in its tip form (``BETA < 0``: it appears or vanishes at a lobe
    tip near the interval) is not interpolated: it goes like a square root of the angle
    to its end, which no polynomial follows."""
    for end in range(ROW_PINS):
        row[end, 6] = 0.0
        row[end, 7] = -1.0
    if slot[a] < 0 or slot[a + 1] < 0:  # not computed there
        return
    n = 0
    for end in range(ROW_PINS):
        if end == 0:
            pin = int(contacts[d, a, slot[a], PIN])
        elif end == 1:
            pin = int(contacts[d, a + 1, slot[a + 1], PIN])
        else:
            pin = hidden[d, a, end - 2]
        if pin < 0:
            continue
        seen = False
        for i in range(n):
            seen |= int(row[i, 7]) == pin
        if seen:
            continue
        y0, r0, c0, y1, r1, c1, ok = _pin_ends(contacts, slot_of, d, a, pin, delta)
        if ok:
            ok = _interpolable(contacts, d, a, slot_of[d, a, pin], delta, h, z1) and _interpolable(
                contacts, d, a + 1, slot_of[d, a + 1, pin], delta, h, z1
            )
        row[n, 0], row[n, 1], row[n, 2] = y0, h * r0, h * h * c0
        row[n, 3], row[n, 4], row[n, 5] = y1, h * r1, h * h * c1
        row[n, 6] = 1.0 if ok else 0.0
        row[n, 7] = pin
        n += 1


@njit(cache=True)
def _interpolable(contacts, d, a, k, delta, h, z1):
    """Whether slot ``k``'s contact at grid point ``a`` is smooth enough in the input angle
    for the quintic interpolant of a grid interval.

    Its ``λ`` is analytic in ``x = sqrt(α + β δ)`` (:mod:`montecarlo.fast.solver`), not in
    the angle. In the tip form (``β < 0``) the contact appears or vanishes at a lobe tip
    nearby and goes like a square root of the angle to that end, which no polynomial
    follows. In the root form ``x = sqrt(u² + δ/c)``, ``u`` the pin's offset from its
    valley root, which moves by ``h/z1`` per grid step: a branch point ``sqrt(δ/c)`` from
    the real axis, so the interpolant holds (to 1e-10 rad, measured) only where ``x`` is
    at least ``ROOT_STEPS`` steps of ``u``.
    """
    beta = contacts[d, a, k, BETA]
    if beta <= 0.0:
        return False
    pin = int(contacts[d, a, k, PIN])
    # A pin off its place by up to w meets the designed contact's offset within δ ± w, and no
    # lower than δ less the inward bound (contact.inward): its branch point taken there (a
    # tangential place also shifts the pin's phase, by w/R, a fraction of a step: measured,
    # 1e-11 rad on the interpolant).
    offset = max(delta[pin, int(contacts[d, a, k, LOBE])] - delta[pin, delta.shape[1] - TRAILING + PLACE_INWARD], 0.0)
    square = contacts[d, a, k, ALPHA] + beta * offset
    limit = ROOT_STEPS * h / z1
    return square >= limit * limit


@njit(cache=True)
def _interpolate(row, u, geometry, d, phi, delta):
    """The envelope inside an interval from :func:`_fill`'s data, at ``u`` (``phi``): the
    smaller of its end carriers' quintic interpolants; where one of them cannot be
    interpolated (its contact appears or vanishes at a lobe tip inside the interval), the
    smaller of their exact contacts. NaN if neither exists."""
    if row[0, 7] < 0.0:  # not computed there
        return np.nan
    smooth = True
    for end in range(ROW_PINS):
        if row[end, 7] >= 0.0 and row[end, 6] <= 0.0:
            smooth = False
    best = np.inf
    for end in range(ROW_PINS):
        if row[end, 7] < 0.0:
            continue
        if smooth:
            value = _quintic(row[end, 0], row[end, 1], row[end, 2], row[end, 3], row[end, 4], row[end, 5], u)
        else:
            value = exact_contact(geometry, d, phi, int(row[end, 7]), delta, np.nan)[0]
        best = min(best, value)
    return np.nan if best == np.inf else best


@njit(cache=True)
def _envelope_at(contacts, slot_of, geometry, d, slot, hidden, delta, phi, h, count):
    """``μ`` of the envelope at any input angle (:func:`_interpolate`)."""
    position = phi / h + 0.5  # grid point a sits at (a − 1/2) h
    a = min(max(math.floor(position), 0), count - 2)
    row = np.empty((ROW_PINS, 8))
    _fill(contacts, slot_of, d, slot, hidden, delta, a, h, geometry[0], row)
    return _interpolate(row, position - a, geometry, d, phi, delta)


# --------------------------------------------------------------------------- exact contacts


@njit(cache=True)
def exact_contact(geometry, d, phi, pin, delta, start):
    """The exact contact of ring pin ``pin`` at input angle ``phi`` on its lobe, as ``μ``
    (:func:`montecarlo.model.contact.flank`, the one the exact solver uses): ``μ``, ``dμ/dφ1``,
    exists, and the contact's curve parameter ``θ`` (a good ``start`` for a nearby input
    angle, or NaN)."""
    if _moved(delta, pin):
        mu, rate, exists, theta, _ = _placed_contact(delta, d, phi, pin, start)
        return mu, rate, exists, theta
    z1, n, r, e = geometry[0], geometry[1], geometry[2], geometry[3]
    direction = 1 if d == 0 else -1
    lobe = contact.lobe(z1, n, direction, phi, pin)
    rotation, rate, exists, theta, _ = contact.flank(z1, n, r, e, direction, phi, pin, delta[pin, lobe], start)
    return direction * rotation, direction * rate, exists, theta


@njit(cache=True)
def _gap(geometry, d, phi, p, q, delta, theta):
    """Which of two pins carries: < 0 while ``p`` does, > 0 once ``q`` does (as
    :func:`montecarlo.model.envelope.switch_gap`), its slope and whether both contacts
    exist; then both ``μ`` and both rates. ``theta`` holds the contacts' curve
    parameters, updated (warm starts)."""
    mp, rp, ep, theta[0] = exact_contact(geometry, d, phi, p, delta, theta[0])
    mq, rq, eq, theta[1] = exact_contact(geometry, d, phi, q, delta, theta[1])
    if ep and eq:
        return mp - mq, rp - rq, True, mp, mq, rp, rq
    if ep:
        return -1.0, 0.0, False, mp, mq, rp, rq
    if eq:
        return 1.0, 0.0, False, mp, mq, rp, rq
    return np.nan, 0.0, False, mp, mq, rp, rq


@njit(cache=True)
def _exact_switch(geometry, d, delta, p, q, lo, hi, guess, bracketed):
    """Input angle where ``q`` takes over from ``p`` in ``[lo, hi]``: Newton on the exact
    contacts from ``guess``, safeguarded by bisection (Numerical Recipes' rtsafe); ``μ``
    there (the larger one-sided value) and both one-sided rates, ok. Bisection alone where
    a contact appears or vanishes (a jump); the one-sided values are then the last ones
    seen either side. ``bracketed``: the tables show ``p`` carrying at ``lo`` and ``q`` at
    ``hi``, so the ends need no check."""
    theta = np.full(2, np.nan)
    xl, xh = lo, hi
    phi = min(max(guess, lo), hi)
    previous = hi - lo
    p_mu = q_mu = np.nan
    p_rate = q_rate = 0.0
    for _ in range(100):
        f, df, smooth, mp, mq, rp, rq = _gap(geometry, d, phi, p, q, delta, theta)
        if math.isnan(f):
            return np.nan, 0.0, 0.0, 0.0, False
        if f < 0.0:
            p_mu, p_rate = mp, rp
        else:
            q_mu, q_rate = mq, rq
        new, xl, xh, previous, newton = roots.safeguarded_step(phi, f, df if smooth else np.nan, xl, xh, previous)
        # λ is exact to ~1e-16 rad and the pins' rates differ by ~1e-4: the switch
        # angle is settled to ~1e-11 rad, far below anything the figures feel.
        if newton and previous <= 1e-11:
            # μ there along the flatter of the two contacts: next to a lobe tip one pin's
            # rate reaches 1e9, and would carry the angle's last round-off into μ.
            mu = mp + rp * (new - phi) if abs(rp) <= abs(rq) else mq + rq * (new - phi)
            return new, mu, rp, rq, True
        phi = new
        if xh - xl <= 1e-13:
            break
    # An end never evaluated (the switch is at it): take that pin's values there, after
    # checking that it carries there unless the tables already showed it.
    if math.isnan(p_mu):
        f, _, _, p_mu, _, p_rate, _ = _gap(geometry, d, lo, p, q, delta, theta)
        if math.isnan(f) or math.isinf(p_mu) or (not bracketed and f > 0.0):
            return np.nan, 0.0, 0.0, 0.0, False
    if math.isnan(q_mu):
        f, _, _, _, q_mu, _, q_rate = _gap(geometry, d, hi, p, q, delta, theta)
        if math.isnan(f) or math.isinf(q_mu) or (not bracketed and f < 0.0):
            return np.nan, 0.0, 0.0, 0.0, False
    return 0.5 * (xl + xh), max(p_mu, q_mu), p_rate, q_rate, True


# --------------------------------------------------------------------------- envelope and switches


@njit(cache=True)
def _lobe_levels(delta, limit, pairs, levels):
    """The profile-error levels either side of the offset each pin meets on each lobe,
    ``levels`` ``(N, z1, 2)``, for the ``pairs`` the bounds read."""
    inverse = LEVELS / limit
    bound = delta.shape[1] - TRAILING + PLACE_BOUND
    nearer = delta.shape[1] - TRAILING + PLACE_INWARD
    ring_moved = delta[delta.shape[0] - 1, RING_MOVED] > 0.0
    for i in range(pairs.shape[0]):
        k, j = pairs[i, 0], pairs[i, 1]
        w = delta[k, bound] if ring_moved else 0.0
        if w > 0.0:
            # A pin off its place by up to w: its signed distance to the disc's pin-centre curve
            # is within w of the designed pin's (and comes down by the inward bound at most), so
            # its μ lies between the designed contact's at δ − inward and at δ + w (μ grows with
            # δ). Beyond the tabulated offsets: no bound (UNBOUNDED, −∞ below and +∞ above).
            low, high = (delta[k, j] - delta[k, nearer]) * inverse, (delta[k, j] + w) * inverse
            levels[k, j, 0] = int(low) if low >= 0.0 else UNBOUNDED
            levels[k, j, 1] = math.ceil(high) if high <= LEVELS else UNBOUNDED
            continue
        level = delta[k, j] * inverse
        lo = min(int(level), LEVELS)
        levels[k, j, 0] = lo
        levels[k, j, 1] = min(lo if level <= lo else lo + 1, LEVELS)


@njit(cache=True)
def _block_bounds(entities, entity_count, bounds, d, b, levels, lower):
    """Lower bound of every contact of block ``b`` for its lobe's error (``levels`` from
    :func:`_lobe_levels`); returns the block's upper bound on the envelope."""
    upper = np.inf
    for e in range(entity_count[d, b]):
        pin, lobe = entities[d, b, e, 0], entities[d, b, e, 1]
        lower[e] = bounds[d, b, e, levels[pin, lobe, 0], 0]
        upper = min(upper, bounds[d, b, e, levels[pin, lobe, 1], 1])
    return upper


@njit(cache=True)
def _envelope_block(tables, d, b, delta, levels, value, slot, xs, rates, lower, candidates, first, last):
    """Carrier slot, its ``μ``, ``x`` and ``dμ/dφ1`` at the grid points of block ``b`` (its
    points ``first .. last``: ``FIRST, LAST`` for all); status. ``lower`` and ``candidates``
    are scratch, of at least three and two entries an entity."""
    contacts, entities, entity_count, bounds = tables.contacts, tables.entities, tables.entity_count, tables.bounds
    count, steps = int(tables.grid[1]), int(tables.grid[3])
    upper = _block_bounds(entities, entity_count, bounds, d, b, levels, lower)
    n = 0
    for e in range(entity_count[d, b]):
        if lower[e] <= upper:
            candidates[n] = e
            n += 1
    start = b * steps
    h, limit = tables.grid[0], tables.grid[4]
    bound = delta.shape[1] - TRAILING + PLACE_BOUND
    ring_moved = delta[delta.shape[0] - 1, RING_MOVED] > 0.0
    for i in range(first, (steps if last < 0 else last) + 1):
        a = start + i
        if a >= count:
            break
        best, best_slot, best_x, best_v, best_rate = np.inf, -1, -1.0, 0.0, np.nan
        moved, ceiling = 0, np.inf
        for c in range(n):
            e = candidates[c]
            k = entities[d, b, e, 2 + i]
            if k < 0:
                continue
            pin, lobe = entities[d, b, e, 0], entities[d, b, e, 1]
            w = delta[pin, bound] if ring_moved else 0.0
            if w > 0.0:
                # Off its place by up to w: its μ lies between the designed contact's at δ − inward, δ + w
                # (:func:`_lobe_levels`). Its lower bound kept (in ``lower``, free by now) and
                # its upper bound taken as a carrier's; the exact contact only if it can carry.
                low, high = -np.inf, np.inf
                if contacts[d, a, k, TRUSTED] > 0.0:
                    nearer = delta[pin, bound - PLACE_BOUND + PLACE_INWARD]
                    if delta[pin, lobe] >= nearer:
                        low = _tabulated(contacts, d, a, k, delta[pin, lobe] - nearer)[0]
                        low = -np.inf if low == np.inf else low - (1e-15 + MARGIN * abs(low))
                    if delta[pin, lobe] + w <= limit:  # (beyond the tables' offsets, no bound)
                        high = _tabulated(contacts, d, a, k, delta[pin, lobe] + w)[0]
                        high += 1e-15 + MARGIN * abs(high)
                # Its lower bound, its middle (the likeliest first) and its upper bound.
                lower[moved], lower[n + moved], lower[2 * n + moved] = low, 0.5 * (low + high), high
                candidates[n + moved] = c
                moved += 1
                ceiling = min(ceiling, high)
                continue
            mu, x, v = _tabulated(contacts, d, a, k, delta[pin, lobe])
            if mu < best:
                best, best_slot, best_x, best_v, best_rate = mu, k, x, v, np.nan
        # The pins off their places that can carry, exactly, the likeliest first: each one's
        # μ is a ceiling for the rest.
        ceiling = min(ceiling, best)
        while moved:
            m = 0
            for j in range(1, moved):
                if lower[n + j] < lower[n + m]:
                    m = j
            low, high, c = lower[m], lower[2 * n + m], candidates[n + m]
            moved -= 1
            lower[m], lower[n + m], lower[2 * n + m] = lower[moved], lower[n + moved], lower[2 * n + moved]
            candidates[n + m] = candidates[n + moved]
            if low > ceiling:
                continue
            e = candidates[c]
            k = entities[d, b, e, 2 + i]
            pin, lobe = entities[d, b, e, 0], entities[d, b, e, 1]
            mu, rate, exists, _, met = _placed_contact(delta, d, (a - 0.5) * h, pin, np.nan)
            if high < np.inf and not (exists and met == lobe):
                return UNTRUSTED  # its upper bound, which may have screened out others, held for no contact
            if exists and mu < best:  # trusted on the tables' lobe only
                best, best_slot, best_x, best_v, best_rate = mu, k, 1.0 if met == lobe else 0.0, 0.0, rate
                ceiling = min(ceiling, best)
        value[a], slot[a], xs[a] = best, best_slot, best_x
        if best_slot < 0:
            return NO_CARRIER
        if not math.isnan(best_rate):
            if best_x <= 0.0:
                return UNTRUSTED
            rates[a] = best_rate
            continue
        if contacts[d, a, best_slot, TRUSTED] <= 0.0 or best_x <= 0.0:
            return UNTRUSTED
        rate = contacts[d, a, best_slot, RATE]
        for j in range(1, TERMS):
            rate = rate * best_v + contacts[d, a, best_slot, RATE + j]
        rates[a] = rate / best_x
    return OK


@njit(cache=True)
def _switches(tables, d, delta, levels, slot, hidden, first, last, switch_angle, switch_value, switches, lower):
    """Solve the carrier switches in grid intervals ``first .. last − 1`` (both ends of each
    computed), appending them after the ``switches`` already found. A pin found carrying
    strictly inside an interval is recorded in ``hidden[d, a]``, for the interpolants.

    Returns status, the largest ratio deviation of the one-sided rates, the number of
    switches and the largest ``μ`` at one of the new switches.
    """
    contacts, slot_of, entities, entity_count, bounds = (
        tables.contacts, tables.slot_of, tables.entities, tables.entity_count, tables.bounds
    )  # fmt: skip
    geometry = _geometry(tables)
    h = tables.grid[0]
    blocks, steps = int(tables.grid[2]), int(tables.grid[3])
    z1 = geometry[0]
    sign = 1.0 if d == 0 else -1.0
    deviation = 0.0
    peak = -np.inf
    stack_lo, stack_hi = np.empty(8), np.empty(8)
    stack_p, stack_q = np.empty(8, np.int64), np.empty(8, np.int64)
    for a in range(first, last):
        p = int(contacts[d, a, slot[a], PIN])
        q = int(contacts[d, a + 1, slot[a + 1], PIN])
        if p == q:
            continue
        lo_angle = (a - 0.5) * h
        py0, pr0, pc0, py1, pr1, pc1, pok = _pin_ends(contacts, slot_of, d, a, p, delta)
        qy0, qr0, qc0, qy1, qr1, qc1, qok = _pin_ends(contacts, slot_of, d, a, q, delta)
        guess = 0.5
        if pok and qok:  # the crossing of the quintic interpolants, as Newton's start
            f0, f1 = py0 - qy0, py1 - qy1
            g0, g1 = h * (pr0 - qr0), h * (pr1 - qr1)
            k0, k1 = h * h * (pc0 - qc0), h * h * (pc1 - qc1)
            lo, hi = 0.0, 1.0
            for _ in range(20):  # to 1e-6 of a step: Newton on the exact contacts does the rest
                middle = 0.5 * (lo + hi)
                if _quintic(f0, g0, k0, f1, g1, k1, middle) > 0.0:
                    hi = middle
                else:
                    lo = middle
            guess = 0.5 * (lo + hi)
        # A third pin may carry inside the interval: then it is split at the switch
        # found, and each part solved again (a small stack of intervals).
        b = min(a // steps, blocks - 1)
        _block_bounds(entities, entity_count, bounds, d, b, levels, lower)
        stack_lo[0], stack_hi[0], stack_p[0], stack_q[0] = lo_angle, lo_angle + h, p, q
        pending, depth = 1, 0
        start, bracketed = lo_angle + guess * h, pok and qok
        while pending > 0:
            pending -= 1
            lo, hi, sp, sq = stack_lo[pending], stack_hi[pending], stack_p[pending], stack_q[pending]
            if depth > 0:
                start, bracketed = 0.5 * (lo + hi), False
            depth += 1
            phi, mu, rp, rq, ok = _exact_switch(geometry, d, delta, sp, sq, lo, hi, start, bracketed)
            if not ok:
                return JUMP, deviation, switches, peak
            slack = 1e-12 + 0.05 * abs(mu)  # the block bounds hold at grid points only
            lowest, inner = mu - 1e-13 - 1e-9 * abs(mu), -1
            u = (phi - lo_angle) / h
            for e in range(entity_count[d, b]):
                if lower[e] > mu + slack:
                    continue
                r = entities[d, b, e, 0]
                if r in (sp, sq):
                    continue
                ry0, rr0, rc0, ry1, rr1, rc1, rok = np.inf, 0.0, 0.0, np.inf, 0.0, 0.0, False
                if not _moved(delta, r):  # (a pin off its place: its exact contact alone)
                    ry0, rr0, rc0, ry1, rr1, rc1, rok = _pin_ends(contacts, slot_of, d, a, r, delta)
                rok = rok and _interpolable(contacts, d, a, slot_of[d, a, r], delta, h, z1)
                rok = rok and _interpolable(contacts, d, a + 1, slot_of[d, a + 1, r], delta, h, z1)
                if rok:  # its interpolant first: only a near miss needs the exact contact
                    near = _quintic(ry0, h * rr0, h * h * rc0, ry1, h * rr1, h * h * rc1, u)
                    if near > mu + 0.01 * abs(mu) + 1e-12:
                        continue
                mr, _, er, _ = exact_contact(geometry, d, phi, r, delta, np.nan)
                if er and mr < lowest:
                    lowest, inner = mr, r
            if inner >= 0:
                if pending + 2 > stack_lo.shape[0] or depth > 8:
                    return HIDDEN, deviation, switches, peak
                known = False
                for i in range(HIDDEN_PINS):
                    known |= hidden[d, a, i] == inner
                if not known:
                    if hidden[d, a, HIDDEN_PINS - 1] >= 0:
                        return HIDDEN, deviation, switches, peak
                    i = 0
                    while hidden[d, a, i] >= 0:
                        i += 1
                    hidden[d, a, i] = inner
                stack_lo[pending], stack_hi[pending], stack_p[pending], stack_q[pending] = lo, phi, sp, inner
                stack_lo[pending + 1], stack_hi[pending + 1] = phi, hi
                stack_p[pending + 1], stack_q[pending + 1] = inner, sq
                pending += 2
                continue
            if phi < 0.0 or phi > TURN:  # the grid's half steps beyond the turn
                continue
            deviation = max(deviation, _deviation(sign * rp, z1), _deviation(sign * rq, z1))
            if switches >= switch_angle.shape[0]:
                return OVERFLOW, deviation, switches, peak
            switch_angle[switches] = phi
            switch_value[switches] = mu
            switches += 1
            peak = max(peak, mu)
    return OK, deviation, switches, peak


@njit(cache=True)
def _edge(tables, slot, delta, phi):
    """The lag envelope's ``μ`` and rate at ``phi`` from the exact contacts of its grid
    interval's end carriers (for the ends of the turn, between grid points)."""
    contacts, geometry = tables.contacts, _geometry(tables)
    h, count = tables.grid[0], int(tables.grid[1])
    a = min(max(math.floor(phi / h + 0.5), 0), count - 2)
    best, rate = np.inf, 0.0
    for end in range(2):
        pin = int(contacts[0, a + end, slot[a + end], PIN])
        mu, r, exists, _ = exact_contact(geometry, LAG, phi, pin, delta, np.nan)
        if exists and mu < best:
            best, rate = mu, r
    return best, rate, best < np.inf


@njit(cache=True)
def _lag(tables, delta, levels, value, slot, hidden, xs, switch_angle, switch_value):
    """The lag (driving) direction over the whole turn: envelope, switches, fluctuation.

    Returns status, the largest ratio deviation, the number of switches and the largest
    ``μ`` at a switch or an end of the turn.
    """
    count, blocks = int(tables.grid[1]), int(tables.grid[2])
    z1 = tables.geometry[0]
    rates = np.empty(count)
    lower = np.empty(3 * tables.entities.shape[2])
    candidates = np.empty(2 * tables.entities.shape[2], np.int64)
    for b in range(blocks):
        status = _envelope_block(tables, LAG, b, delta, levels, value, slot, xs, rates, lower, candidates, FIRST, LAST)
        if status != OK:
            return status, 0.0, 0, 0.0
    # |i/i0 − 1| grows with the rate's distance from zero either way: only the extremes
    # count. Grid points 1 .. count − 2 lie inside the turn; its ends are solved exactly.
    low, high = rates[1], rates[1]
    for a in range(2, count - 1):
        low, high = min(low, rates[a]), max(high, rates[a])
    ends = -np.inf
    for phi in (0.0, TURN):
        mu, rate, ok = _edge(tables, slot, delta, phi)
        if not ok:
            return JUMP, 0.0, 0, 0.0
        low, high, ends = min(low, rate), max(high, rate), max(ends, mu)
    deviation = max(_deviation(low, z1), _deviation(high, z1))
    status, at_switches, switches, peak = _switches(
        tables, LAG, delta, levels, slot, hidden, FIRST, count - 1, switch_angle, switch_value, FIRST, lower
    )
    peak = max(peak, ends)
    return status, max(deviation, at_switches), switches, peak


@njit(cache=True)
def _lag_minimum(tables, slot, delta, value):
    """Smallest lag over the turn: the grid minimum refined along its carrier, and the
    turn's ends."""
    contacts, slot_of = tables.contacts, tables.slot_of
    h, count = tables.grid[0], int(tables.grid[1])
    a = 1 + np.argmin(value[1 : count - 1])
    best = value[a]
    for phi in (0.0, TURN):
        best = min(best, _edge(tables, slot, delta, phi)[0])
    pin = int(contacts[0, a, slot[a], PIN])
    for start in (a - 1, a):
        if start < 0 or start > count - 2:
            continue
        y0, r0, c0, y1, r1, c1, ok = _pin_ends(contacts, slot_of, LAG, start, pin, delta)
        if not ok:
            continue
        m0, m1, k0, k1 = h * r0, h * r1, h * h * c0, h * h * c1
        # golden section on the quintic (the minimum is smooth), inside the turn
        lo, hi = max(0.0, 0.5 - start), min(1.0, TURN / h + 0.5 - start)  # u of φ = 0 and 2π
        c, e = roots.golden_points(lo, hi)
        fc, fe = -_quintic(y0, m0, k0, y1, m1, k1, c), -_quintic(y0, m0, k0, y1, m1, k1, e)
        for _ in range(50):
            lo, hi, c, e, fc, fe, left = roots.golden_step(lo, hi, c, e, fc, fe)
            if left:
                fc = -_quintic(y0, m0, k0, y1, m1, k1, c)
            else:
                fe = -_quintic(y0, m0, k0, y1, m1, k1, e)
            if hi - lo < 1e-9:
                break
        best = min(best, _quintic(y0, m0, k0, y1, m1, k1, 0.5 * (lo + hi)))
    return best


# --------------------------------------------------------------------------- bores and lost motion


@njit(cache=True)
def half_range(radius, g, reach):
    """Half the angular range of one bore, ``2·asin(sqrt(share))`` (docs/model.md §5.2), from
    ``g = |A_j| − r`` (bore centre to the flange's centre, minus the pin circle radius)."""
    q = 1.0 + g / radius  # |A_j| / r
    share = (reach - g) * (reach + g) / (4.0 * radius * radius * q)
    if share <= 0.0:
        return 0.0
    if share >= 1.0:
        return math.pi
    x = math.sqrt(share)
    if x < 0.1:  # asin's series, exact to 1e-13 here
        x2 = x * x
        return 2.0 * x * (1.0 + x2 * (1.0 / 6.0 + x2 * (3.0 / 40.0 + x2 * (5.0 / 112.0 + x2 * (35.0 / 1152.0)))))
    return 2.0 * math.asin(x)


@njit(cache=True)
def _bore_moved(delta, j):
    """Whether bore ``j`` or its output pin is off its place, or the eccentric."""
    last = delta[delta.shape[0] - 1]
    return last[BORES_MOVED] > 0.0 and delta[int(last[PINS]) + j, BORE_BOUND] > 0.0


@njit(cache=True)
def _bore_placed(delta, phi, lam, j, reach):
    """:func:`_bore_anywhere` of bore ``j`` with the bore, its output pin or the eccentric off
    their places: from the as-built centres, as :func:`montecarlo.model.mechanism.bore_limits`
    has it (docs/model.md §2.4). The half-width is NaN where the bore holds its pin at no
    output angle."""
    sample = delta[delta.shape[0] - 1]
    z1, radius, centre = sample[Z1], sample[BOLT_RADIUS], sample[CENTRE]
    row = delta[int(sample[PINS]) + j]
    c, s = row[BORE_COS], row[BORE_SIN]
    out, on = radius + row[BORE_RADIAL], row[BORE_TANGENTIAL]
    bx, by = out * c - on * s, out * s + on * c  # the bore's centre on the disc
    out, on = radius + row[PIN_RADIAL], row[PIN_TANGENTIAL]
    px, py = out * c - on * s, out * s + on * c  # its pin's on the flange
    disc = lam - phi / z1
    cd, sd = math.cos(disc), math.sin(disc)
    ax = centre * math.cos(phi) + cd * bx - sd * by  # A_j = O2 + Rot(φ2) b_j
    ay = centre * math.sin(phi) + sd * bx + cd * by
    length, pin_length = math.sqrt(ax * ax + ay * ay), math.sqrt(px * px + py * py)
    gap = length - pin_length
    share = (reach - gap) * (reach + gap) / (4.0 * length * pin_length)  # sin²(h/2), the law of cosines
    if 1.0 - 2.0 * share > 1.0 + 1e-12:  # as the exact solver's strict bores
        return np.nan, np.nan
    half = 2.0 * math.asin(math.sqrt(min(max(share, 0.0), 1.0)))
    return math.atan2(ay * px - ax * py, ax * px + ay * py) + phi / z1 - lam, half


@njit(cache=True)
def _bore_anywhere(geometry, bore_angles, phi, lam, j, reach):
    """Centre ``m`` and half-width of bore ``j``'s range of output angle (relative to the
    disc), disc at ``λ`` from nominal, at any input angle, exactly (as designed: a bore off
    its place is :func:`_bore_placed`'s)."""
    eps, radius = geometry[4], geometry[5]
    w = phi * (1.0 + 1.0 / geometry[0]) - lam
    cw, sw = math.cos(w), math.sin(w)
    c = cw * bore_angles[0, j] + sw * bore_angles[1, j]  # cos(w − β_j)
    s = sw * bore_angles[0, j] - cw * bore_angles[1, j]
    q = math.sqrt(1.0 + 2.0 * eps * c + eps * eps)
    gap = radius * (2.0 * eps * c + eps * eps) / (q + 1.0)
    return math.atan2(eps * s, 1.0 + eps * c), half_range(radius, gap, reach)


@njit(cache=True)
def _bore_candidates(bounds, n_bores, b, levels, pruned, plus, minus):
    """Bores that can bind the largest and the smallest output angle in block ``b``."""
    if not pruned:
        for j in range(n_bores):
            plus[j], minus[j] = j, j
        return n_bores, n_bores
    ceiling, floor = np.inf, -np.inf
    for j in range(n_bores):
        hi = levels[j, 1]
        ceiling = min(ceiling, bounds[b, j, hi, 1])  # m + half grows with the clearance
        floor = max(floor, bounds[b, j, hi, 2])  # m − half falls with it
    n_plus = n_minus = 0
    for j in range(n_bores):
        lo = levels[j, 0]
        if bounds[b, j, lo, 0] <= ceiling:
            plus[n_plus] = j
            n_plus += 1
        if bounds[b, j, lo, 3] >= floor:
            minus[n_minus] = j
            n_minus += 1
    return n_plus, n_minus


@njit(cache=True)
def _play_anywhere(geometry, bore_angles, phi, lag, lead, reach, plus, n_plus, minus, n_minus, delta):
    """Output play at ``phi``: the largest minus the smallest output angle the bores allow,
    with the disc at its lag and at its lead limit [rad]; NaN where a bore holds its pin at
    no angle."""
    top, bottom = np.inf, -np.inf
    moved = delta[delta.shape[0] - 1, BORES_MOVED] > 0.0
    for i in range(n_plus):
        m, half = _range_of(geometry, bore_angles, phi, lag, plus[i], reach, delta, moved)
        if math.isnan(half):
            return np.nan
        top = min(top, m + half)
    for i in range(n_minus):
        m, half = _range_of(geometry, bore_angles, phi, lead, minus[i], reach, delta, moved)
        if math.isnan(half):
            return np.nan
        bottom = max(bottom, m - half)
    return (lag + top) - (lead + bottom)


@njit(cache=True)
def _range_of(geometry, bore_angles, phi, lam, j, reach, delta, moved):
    """:func:`_bore_anywhere`, or :func:`_bore_placed` where ``moved`` (the sample's bores off
    their places) and bore ``j`` is."""
    if moved and _bore_moved(delta, j):
        return _bore_placed(delta, phi, lam, j, reach[j])
    return _bore_anywhere(geometry, bore_angles, phi, lam, j, reach[j])


@njit(cache=True)
def _candidates_near(tables, bore_bounds, levels, pruned, phi, plus, minus):
    """Bores that can bind the largest and the smallest output angle within a grid step of
    ``phi`` (the blocks either side)."""
    h, blocks, steps = tables.grid[0], int(tables.grid[2]), int(tables.grid[3])
    n_bores = tables.bore_angles.shape[1]
    b_lo = min(max(int((phi - h) / h + 0.5) // steps, 0), blocks - 1)
    b_hi = min(max(int((phi + h) / h + 0.5) // steps, 0), blocks - 1)
    n_plus, n_minus = _bore_candidates(bore_bounds, n_bores, b_lo, levels, pruned, plus, minus)
    if b_hi != b_lo:  # the union of both blocks' candidates
        extra_plus, extra_minus = np.empty(n_bores, np.int64), np.empty(n_bores, np.int64)
        m_plus, m_minus = _bore_candidates(bore_bounds, n_bores, b_hi, levels, pruned, extra_plus, extra_minus)
        for i in range(m_plus):
            if extra_plus[i] not in plus[:n_plus]:
                plus[n_plus] = extra_plus[i]
                n_plus += 1
        for i in range(m_minus):
            if extra_minus[i] not in minus[:n_minus]:
                minus[n_minus] = extra_minus[i]
                n_minus += 1
    return n_plus, n_minus


@njit(cache=True)
def _cache_near(tables, delta, slots, hidden, phi, intervals):
    """Both directions' carriers of the grid intervals around ``phi`` (three, or the one
    that holds it), and the first's index."""
    h, count = tables.grid[0], int(tables.grid[1])
    if intervals == 3:
        base = min(max(math.floor((phi - h) / h + 0.5), 0), count - 4)
    else:
        base = min(max(math.floor(phi / h + 0.5), 0), count - 2)
    cache = np.empty((2, intervals, ROW_PINS, 8))
    for d in range(2):
        for i in range(intervals):
            _fill(tables.contacts, tables.slot_of, d, slots[d], hidden, delta, base + i, h, tables.geometry[0],
                  cache[d, i])  # fmt: skip
    return cache, base


@njit(cache=True)
def _refine_play(tables, bore_bounds, delta, reach, slots, hidden, levels, pruned, phi, plus, minus):
    """Largest play within one grid step of ``phi``, by golden section [rad]."""
    geometry, bore_angles, h = _geometry(tables), tables.bore_angles, tables.grid[0]
    n_plus, n_minus = _candidates_near(tables, bore_bounds, levels, pruned, phi, plus, minus)
    # The bracket spans two grid intervals: both directions' carriers there, once.
    cache, base = _cache_near(tables, delta, slots, hidden, phi, 3)
    lo, hi = max(phi - h, 0.0), min(phi + h, TURN)  # inside the turn
    c, e = roots.golden_points(lo, hi)
    fc = _play_cached(geometry, bore_angles, cache, base, h, c, delta, reach, plus, n_plus, minus, n_minus)
    fe = _play_cached(geometry, bore_angles, cache, base, h, e, delta, reach, plus, n_plus, minus, n_minus)
    best = max(fc, fe)
    while hi - lo > _GOLDEN_TOL:
        if math.isnan(fc) or math.isnan(fe):
            return np.nan
        lo, hi, c, e, fc, fe, left = roots.golden_step(lo, hi, c, e, fc, fe)
        new = c if left else e
        value = _play_cached(geometry, bore_angles, cache, base, h, new, delta, reach, plus, n_plus, minus, n_minus)
        if math.isnan(value):
            return np.nan
        if left:
            fc = value
        else:
            fe = value
        best = max(best, value)
    return best


@njit(cache=True)
def _envelopes_cached(geometry, cache, base, h, phi, delta):
    """The disc's lag and lead limits at ``phi`` from the cached carriers [rad]."""
    position = phi / h + 0.5
    i = min(max(math.floor(position) - base, 0), cache.shape[1] - 1)
    u = position - (base + i)
    lag = _interpolate(cache[0, i], u, geometry, LAG, phi, delta)
    return lag, -_interpolate(cache[1, i], u, geometry, LEAD, phi, delta)


@njit(cache=True)
def _play_cached(geometry, bore_angles, cache, base, h, phi, delta, reach, plus, n_plus, minus, n_minus):
    lag, lead = _envelopes_cached(geometry, cache, base, h, phi, delta)
    return _play_anywhere(geometry, bore_angles, phi, lag, lead, reach, plus, n_plus, minus, n_minus, delta)


@njit(cache=True)
def _crossing(geometry, bore_angles, cache, base, h, phi, delta, reach, side, p, q):
    """``side · (L_p − L_q)`` at ``phi``: bore ``p``'s own limit of the output angle less
    bore ``q``'s, upper ends (``side`` +1, the disc at its lag limit) or lower (−1)."""
    lag, lead = _envelopes_cached(geometry, cache, base, h, phi, delta)
    lam = lag if side > 0 else lead
    moved = delta[delta.shape[0] - 1, BORES_MOVED] > 0.0
    m, half = _range_of(geometry, bore_angles, phi, lam, p, reach, delta, moved)
    m_q, half_q = _range_of(geometry, bore_angles, phi, lam, q, reach, delta, moved)
    return side * (m - m_q) + (half - half_q)


@njit(cache=True)
def _kink_play(tables, bore_bounds, delta, reach, slots, hidden, levels, pruned, a, side, p, q, plus, minus):
    """The play where the bore that sets its upper end (``side`` +1) or its lower end (−1)
    changes from ``p`` (at grid point ``a``) to ``q`` (at ``a + 1``): at the crossing of
    their limits, by Illinois' false position [rad]."""
    geometry, bore_angles, h = _geometry(tables), tables.bore_angles, tables.grid[0]
    n_plus, n_minus = _candidates_near(tables, bore_bounds, levels, pruned, a * h, plus, minus)
    cache, base = _cache_near(tables, delta, slots, hidden, a * h, 1)
    lo, hi = (a - 0.5) * h, (a + 0.5) * h
    f_lo = _crossing(geometry, bore_angles, cache, base, h, lo, delta, reach, side, p, q)  # ≤ 0: p binds
    f_hi = _crossing(geometry, bore_angles, cache, base, h, hi, delta, reach, side, p, q)  # ≥ 0: q binds
    x = lo if f_lo >= 0.0 else hi  # (the grid's second-order bores disagree at the very crossing)
    if f_lo < 0.0 < f_hi:
        sided = 0
        x = roots.false_position(lo, hi, f_lo, f_hi)
        for _ in range(100):
            f = _crossing(geometry, bore_angles, cache, base, h, x, delta, reach, side, p, q)
            if f == 0.0 or math.isnan(f):
                break
            lo, hi, f_lo, f_hi, sided = roots.illinois_step(x, f, lo, hi, f_lo, f_hi, sided)
            if hi - lo <= _KINK_TOL * (1.0 + abs(x)):
                break
            x = roots.false_position(lo, hi, f_lo, f_hi)
    return _play_cached(geometry, bore_angles, cache, base, h, x, delta, reach, plus, n_plus, minus, n_minus)


@njit(cache=True)
def _step_change(play, a):
    """Largest change of the play over one grid step either side of ``a``."""
    change = 0.0
    if a > 0 and not math.isnan(play[a - 1]):
        change = abs(play[a] - play[a - 1])
    if a < play.size - 1 and not math.isnan(play[a + 1]):
        change = max(change, abs(play[a + 1] - play[a]))
    return change


@njit(cache=True)
def _limit_of(bore_geometry, radius, reach, values, a, j, side, delta, moved):
    """:func:`_bore_limit`, or where ``moved`` (the sample's bores off their places) and bore
    ``j`` is, that limit exactly (:func:`_bore_placed`; NaN where it holds its pin at no angle)."""
    if moved and _bore_moved(delta, j):
        lam = values[0, a] if side > 0 else -values[1, a]
        m, half = _bore_placed(delta, (a - 0.5) * delta[delta.shape[0] - 1, STEP], lam, j, reach[j])
        return lam + m + side * half
    return _bore_limit(bore_geometry, radius, reach, values, a, j, side)


@njit(cache=True)
def _bore_limit(bore_geometry, radius, reach, values, a, j, side):
    """Bore ``j``'s own limit of the output angle at grid point ``a`` [rad]: its upper end
    with the disc at its lag limit (``side`` +1), its lower end at the lead limit (−1);
    each bore's range to second order in the disc's small rotation."""
    lam = values[0, a] if side > 0 else -values[1, a]
    g = bore_geometry[a, j]
    m = g[0] - lam * g[1] + 0.5 * lam * lam * g[2]  # w = w0 − λ, to second order
    gap = g[3] - lam * g[4] + 0.5 * lam * lam * g[5]
    return lam + m + side * half_range(radius, gap, reach[j])


@njit(cache=True)
def _grid_play(bore_geometry, radius, reach, values, a, plus, n_plus, minus, n_minus, binding, delta):
    """Output play at grid point ``a`` from both envelopes there [rad]; the bores that set
    its upper and its lower end into ``binding[a]``."""
    top, bottom = np.inf, -np.inf
    if delta[delta.shape[0] - 1, BORES_MOVED] > 0.0:  # the sample's bores off their places: exactly
        for k in range(n_plus):
            value = _limit_of(bore_geometry, radius, reach, values, a, plus[k], 1, delta, True)
            if math.isnan(value):  # a bore off its place that holds its pin at no angle
                return np.nan
            if value < top:
                top, binding[a, 0] = value, plus[k]
        for k in range(n_minus):
            value = _limit_of(bore_geometry, radius, reach, values, a, minus[k], -1, delta, True)
            if math.isnan(value):
                return np.nan
            if value > bottom:
                bottom, binding[a, 1] = value, minus[k]
        return top - bottom
    for k in range(n_plus):
        value = _bore_limit(bore_geometry, radius, reach, values, a, plus[k], 1)
        if value < top:
            top, binding[a, 0] = value, plus[k]
    for k in range(n_minus):
        value = _bore_limit(bore_geometry, radius, reach, values, a, minus[k], -1)
        if value > bottom:
            bottom, binding[a, 1] = value, minus[k]
    return top - bottom


@njit(cache=True)
def _lost_motion(
    tables, bore_tables, delta, lobe_levels, clearance, slots, hidden, values, xs, switch_angles, switch_values,
    lag_switches,
):  # fmt: skip
    """Largest output play over the turn [rad], and a status.

    The lead envelope is computed only where it is needed. Each block of the grid gets a
    bound on the play: the lag envelope's largest value there (grid points and switches),
    the lead contacts' tabulated bound and the bores' bounds on the output range. From the
    block with the largest bound down, while a block can still hold more than the largest
    play found: the lead envelope there (and in its neighbours), its switches, the play at
    its grid points (each bore's range to second order in the disc's small rotation, and
    only the bores that can bind there) and at every switch (where the tooth play has a
    kink). Then golden section around the grid maxima that can hold more.
    """
    contacts, slot_of, geometry, bore_angles = tables.contacts, tables.slot_of, _geometry(tables), tables.bore_angles
    entities, entity_count, bounds = tables.entities, tables.entity_count, tables.bounds
    h = tables.grid[0]
    count, blocks, steps = int(tables.grid[1]), int(tables.grid[2]), int(tables.grid[3])
    bore_geometry, bore_bounds = bore_tables.geometry, bore_tables.bounds
    clearance_low, clearance_step = bore_tables.clearance[0], bore_tables.clearance[1]
    radius = geometry[5]
    n_bores = bore_angles.shape[1]
    reach = geometry[3] + clearance
    levels = np.empty((n_bores, 2), np.int64)
    pruned = TRUE
    pins = int(delta[delta.shape[0] - 1, PINS])
    for j in range(n_bores):
        # A bore, its pin or the eccentric off their places by up to D in all: the bore's range
        # lies within those of the designed bore with D less and D more clearance.
        moved = delta[pins + j, BORE_BOUND]
        low = (clearance[j] - moved - clearance_low) / clearance_step
        high = (clearance[j] + moved - clearance_low) / clearance_step
        if low < -1e-9 or high > LEVELS + 1e-9:
            pruned = False  # outside the tabulated clearances: every bore, every time
        levels[j, 0] = int(min(max(low, 0.0), float(LEVELS)))
        levels[j, 1] = min(math.ceil(min(max(high, 0.0), float(LEVELS))), LEVELS)
    plus, minus = np.empty(2 * n_bores, np.int64), np.empty(2 * n_bores, np.int64)
    next_plus, next_minus = np.empty(n_bores, np.int64), np.empty(n_bores, np.int64)
    lower = np.empty(3 * entities.shape[2])
    candidates = np.empty(2 * entities.shape[2], np.int64)

    # Bounds per block.
    lag_peak = np.full(blocks, -np.inf)
    for i in range(lag_switches):
        b = min(max(math.floor(switch_angles[0, i] / h + 0.5), 0) // steps, blocks - 1)
        lag_peak[b] = max(lag_peak[b], switch_values[0, i])
    bound = np.empty(blocks)
    for b in range(blocks):
        lag = lag_peak[b]
        for a in range(b * steps, min((b + 1) * steps, count - 1) + 1):
            lag = max(lag, values[0, a])
        lead = _block_bounds(entities, entity_count, bounds, LEAD, b, lobe_levels, lower)
        top, bottom = np.inf, -np.inf
        for j in range(n_bores):
            top = min(top, bore_bounds[b, j, levels[j, 1], 1])  # m + half grows with the clearance
            bottom = max(bottom, bore_bounds[b, j, levels[j, 1], 2])  # m − half falls with it
        bound[b] = lag + lead + 1e-3 * abs(lead) + top - bottom if pruned else np.inf

    rates = np.empty(count)
    slots[1, :] = -1
    lead_angles, lead_values = switch_angles[1], switch_values[1]
    lead_switches = FIRST
    play = np.full(count, np.nan)
    binding = np.full((count, 2), -1, np.int64)  # the bores that set the play's upper and lower end
    best = -np.inf
    for b in np.argsort(-bound):
        if bound[b] < best:
            break
        # The lead envelope in the block, and at the few points next door that the play's
        # neighbours and the golden sections reach (two before, three after).
        for nb, i0, i1 in ((b, 0, steps), (b - 1, steps - 2, steps - 1), (b + 1, 1, 3)):
            if nb < 0 or nb >= blocks:
                continue
            todo = False
            for a in range(nb * steps + i0, min(nb * steps + i1, count - 1) + 1):
                todo |= slots[1, a] < 0
            if todo:
                status = _envelope_block(
                    tables, LEAD, nb, delta, lobe_levels, values[1], slots[1], xs[1], rates, lower, candidates, i0, i1
                )
                if status != OK:
                    return status, np.nan
        first = lead_switches
        status, _, lead_switches, _ = _switches(
            tables, LEAD, delta, lobe_levels, slots[1], hidden, b * steps, min((b + 1) * steps, count - 1),
            lead_angles, lead_values, lead_switches, lower,
        )  # fmt: skip
        if status != OK:
            return status, np.nan
        n_plus, n_minus = _bore_candidates(bore_bounds, n_bores, b, levels, pruned, plus, minus)
        # Grid points 1 .. count − 2 lie inside the turn; its ends are taken as they are.
        for a in range(max(b * steps, 1), min((b + 1) * steps, count - 2) + 1):
            if math.isnan(play[a]):
                play[a] = _grid_play(
                    bore_geometry, radius, reach, values, a, plus, n_plus, minus, n_minus, binding, delta
                )
                if math.isnan(play[a]):
                    return JUMP, np.nan
                if play[a] < -ROOM:  # no output angle fits every bore: parts off their places jam
                    return CROWDED, np.nan
                best = max(best, play[a])
        for a in (b * steps - 1, (b + 1) * steps + 1):  # one beyond either end, for the peaks' neighbours
            if 1 <= a < count - 1 and math.isnan(play[a]):
                other = min(a // steps, blocks - 1)
                n_p, n_m = _bore_candidates(bore_bounds, n_bores, other, levels, pruned, next_plus, next_minus)
                play[a] = _grid_play(
                    bore_geometry, radius, reach, values, a, next_plus, n_p, next_minus, n_m, binding, delta
                )
                if math.isnan(play[a]):
                    return JUMP, np.nan
                if play[a] < -ROOM:
                    return CROWDED, np.nan
                best = max(best, play[a])
        for phi in (0.0, TURN):
            if min(max(math.floor(phi / h + 0.5), 0) // steps, blocks - 1) == b:
                lag = _envelope_at(contacts, slot_of, geometry, LAG, slots[0], hidden, delta, phi, h, count)
                lead = -_envelope_at(contacts, slot_of, geometry, LEAD, slots[1], hidden, delta, phi, h, count)
                value = _play_anywhere(
                    geometry, bore_angles, phi, lag, lead, reach, plus, n_plus, minus, n_minus, delta
                )
                if math.isnan(value):
                    return JUMP, np.nan
                best = max(best, value)
        # The switches in this block: kinks of the tooth play, exact.
        for d in range(2):
            for i in range(first if d == 1 else 0, lead_switches if d == 1 else lag_switches):
                phi = switch_angles[d, i]
                if min(max(math.floor(phi / h + 0.5), 0) // steps, blocks - 1) != b:
                    continue
                other = _envelope_at(contacts, slot_of, geometry, 1 - d, slots[1 - d], hidden, delta, phi, h, count)
                lag, lead = (switch_values[0, i], -other) if d == 0 else (other, -switch_values[1, i])
                value = _play_anywhere(
                    geometry, bore_angles, phi, lag, lead, reach, plus, n_plus, minus, n_minus, delta
                )
                if math.isnan(value):
                    return JUMP, np.nan
                best = max(best, value)
    # Golden section around the grid maxima whose neighbourhood might hold more than the
    # largest value seen: a peak between grid points rises above its grid point by about
    # the play's change over one step at most. The largest first, so that the others
    # are measured against a refined value.
    peaks = np.empty(count, np.int64)
    found = 0
    for a in range(count):
        if math.isnan(play[a]):
            continue
        left = play[a - 1] if a > 0 else -np.inf
        right = play[a + 1] if a < count - 1 else -np.inf
        # An unevaluated neighbour lies in a block that cannot reach the largest value.
        if not (left <= play[a] or math.isnan(left)) or not (right <= play[a] or math.isnan(right)):
            continue
        if play[a] + _step_change(play, a) >= best:
            peaks[found] = a
            found += 1
    peaks = peaks[:found][np.argsort(-play[peaks[:found]])]
    result = best
    for a in peaks:
        if play[a] + _step_change(play, a) < result:
            continue
        refined = _refine_play(
            tables, bore_bounds, delta, reach, slots, hidden, levels, pruned, (a - 0.5) * h, plus, minus
        )
        if math.isnan(refined):
            return JUMP, np.nan
        result = max(result, refined)
    moved = delta[delta.shape[0] - 1, BORES_MOVED] > 0.0
    # And every step over which the bore that binds changes: the play has a kink there (the
    # least upper limit, the largest lower one) whose sides can be as steep as a square root
    # where a bore's range closes, so that it stands far above both grid points.
    for a in range(1, count - 2):
        if math.isnan(play[a]) or math.isnan(play[a + 1]):
            continue
        if binding[a, 0] == binding[a + 1, 0] and binding[a, 1] == binding[a + 1, 1]:
            continue
        # Each bore's limit being monotone over a step, the kink lies below both bores' larger
        # end values; a kink of an envelope inside the step rises by about its change over it.
        top = np.inf
        for j in (binding[a, 0], binding[a + 1, 0]):
            top = min(top, max(_limit_of(bore_geometry, radius, reach, values, a, j, 1, delta, moved),
                               _limit_of(bore_geometry, radius, reach, values, a + 1, j, 1, delta, moved)))  # fmt: skip
        bottom = -np.inf
        for j in (binding[a, 1], binding[a + 1, 1]):
            below = _limit_of(bore_geometry, radius, reach, values, a, j, -1, delta, moved)
            bottom = max(
                bottom, min(below, _limit_of(bore_geometry, radius, reach, values, a + 1, j, -1, delta, moved))
            )
        slack = abs(values[0, a + 1] - values[0, a]) + abs(values[1, a + 1] - values[1, a])
        if top - bottom + slack < result:
            continue
        for side in (1, -1):
            p, q = binding[a, 0 if side > 0 else 1], binding[a + 1, 0 if side > 0 else 1]
            if p == q:
                continue
            value = _kink_play(tables, bore_bounds, delta, reach, slots, hidden, levels, pruned, a, side, p, q, plus,
                               minus)  # fmt: skip
            if math.isnan(value):
                return JUMP, np.nan
            result = max(result, value)
    return OK, result


@njit(cache=True)
def _bore_gap(geometry, bore_angles, phi, lag, clearance):
    """Largest bore gap with the output held at zero, disc driven (the seed's eq. 2) [mm]."""
    z1, e, radius = geometry[0], geometry[3], geometry[5]
    disc = lag - phi / z1
    cx, cy = e * math.cos(phi), e * math.sin(phi)
    cd, sd = math.cos(disc) - 1.0, math.sin(disc)
    worst = -np.inf
    for j in range(bore_angles.shape[1]):
        bx, by = radius * bore_angles[0, j], radius * bore_angles[1, j]
        gx = cx + cd * bx - sd * by
        gy = cy + sd * bx + cd * by
        worst = max(worst, math.sqrt(gx * gx + gy * gy) - e - clearance[j])
    return worst


@njit(cache=True)
def _backlash(tables, delta, clearance, slot, hidden, value):
    """``φ0`` and the input angle of the first bore contact [rad]; NaN where unsure."""
    contacts, slot_of, geometry, bore_angles = tables.contacts, tables.slot_of, _geometry(tables), tables.bore_angles
    h, count = tables.grid[0], int(tables.grid[1])
    z1 = geometry[0]
    phi0 = 0.0
    if delta[: int(geometry[1]), : int(z1)].max() > 0.0:
        # Phase A: the first grid interval where λ(φ1) − φ1/z1 turns negative.
        first = -1
        for a in range(1, count):
            if value[a] - (a - 0.5) * h / z1 < 0.0:
                first = a
                break
        if first < 0:
            return np.nan, np.nan
        lo, hi = max((first - 1.5) * h, 0.0), (first - 0.5) * h
        row = np.empty((ROW_PINS, 8))
        _fill(contacts, slot_of, LAG, slot, hidden, delta, first - 1, h, z1, row)
        # The disc's lead over the held output, φ1/z1 − λ(φ1): negative while the disc is
        # held, positive once a tooth has touched; a bracketed root (Illinois).
        f_lo = lo / z1 - _interpolate(row, lo / h + 0.5 - (first - 1), geometry, LAG, lo, delta)
        f_hi = hi / z1 - _interpolate(row, hi / h + 0.5 - (first - 1), geometry, LAG, hi, delta)
        if math.isnan(f_lo) or math.isnan(f_hi):
            return np.nan, np.nan
        side, x = 0, lo
        if f_lo < 0.0:  # else a tooth touches at the bracket's start already
            for _ in range(100):
                previous = x
                x = roots.false_position(lo, hi, f_lo, f_hi)
                f = x / z1 - _interpolate(row, x / h + 0.5 - (first - 1), geometry, LAG, x, delta)
                if math.isnan(f):
                    return np.nan, np.nan
                lo, hi, f_lo, f_hi, side = roots.illinois_step(x, f, lo, hi, f_lo, f_hi, side)
                if f == 0.0 or abs(x - previous) < 1e-15 or hi - lo < 1e-15:
                    break
        phi0 = x
    if clearance.min() == 0.0:  # a bore without clearance touches its pin at once
        return phi0, phi0
    # Phase B: march grid points from φ0 until a bore closes, then bisect.
    position = phi0
    following = (math.floor(position / h + 0.5) + 0.5) * h
    while True:
        a = round(following / h + 0.5)
        if a >= count:
            return phi0, np.nan
        if _bore_gap(geometry, bore_angles, following, value[a], clearance) >= 0.0:
            break
        position = following
        following = following + h
    lo, hi = position, following
    interval = a - 1  # following is grid point a; position lies in the interval before it
    row = np.empty((ROW_PINS, 8))
    _fill(contacts, slot_of, LAG, slot, hidden, delta, interval, h, z1, row)
    # The Illinois variant of regula falsi: the gap is smooth in the bracket.
    f_lo = _bore_gap(
        geometry, bore_angles, lo, _interpolate(row, lo / h + 0.5 - interval, geometry, LAG, lo, delta), clearance
    )
    f_hi = _bore_gap(
        geometry, bore_angles, hi, _interpolate(row, hi / h + 0.5 - interval, geometry, LAG, hi, delta), clearance
    )
    if math.isnan(f_lo) or math.isnan(f_hi):
        return phi0, np.nan
    if f_lo > 0.0:  # closed already at the bracket's start (φ0 itself)
        return phi0, lo
    side, x = 0, lo
    for _ in range(100):
        previous = x
        x = roots.false_position(lo, hi, f_lo, f_hi)
        lag = _interpolate(row, x / h + 0.5 - interval, geometry, LAG, x, delta)
        if math.isnan(lag):
            return phi0, np.nan
        f = _bore_gap(geometry, bore_angles, x, lag, clearance)
        lo, hi, f_lo, f_hi, side = roots.illinois_step(x, f, lo, hi, f_lo, f_hi, side)
        if f == 0.0 or abs(x - previous) < 1e-15 or hi - lo < 1e-15:
            break
    return phi0, x


# --------------------------------------------------------------------------- the kernel


@njit(cache=True)
def _sample(tables, delta, ring, places, s, work):
    """Sample ``s`` into ``work`` (the layout of :data:`PIN_X` ..): the offset each pin
    meets on each lobe, their sum ``(N, z1)`` (:func:`montecarlo.model.envelope.pair_errors`),
    then the parts' places (``places`` row ``s``, :func:`montecarlo.fast.solver.place_array`'s layout, or none) and the
    bounds on how far each pin and each bore moved relative to the disc's centre. Returns
    whether any part is off its place."""
    g = tables.geometry
    n, z, n_cs = ring.shape[1], delta.shape[1], tables.bore_angles.shape[1]
    columns = work.shape[1] - TRAILING
    work[:n, columns:] = 0.0  # the offsets are all written below; the rest is in place unless set
    work[n:] = 0.0
    for k in range(n):
        for j in range(z):
            work[k, j] = delta[s, j] + ring[s, k]
    last = work[work.shape[0] - 1]
    last[CENTRE], last[STEP], last[Z1], last[PINS] = g[3], tables.grid[0], g[0], g[1]
    last[RADIUS], last[ECCENTRICITY], last[BOLT_RADIUS] = g[2], g[3], g[5]
    for j in range(n_cs):
        work[n + j, BORE_COS], work[n + j, BORE_SIN] = tables.bore_angles[0, j], tables.bore_angles[1, j]
    if places.shape[1] == 0:
        return False
    row = places[s]
    moved = False
    for i in range(row.size):
        moved |= row[i] != 0.0
    if not moved:
        return False
    shift = row[2 * n]  # the eccentricity's error
    last[CENTRE] = g[3] + shift
    last[RING_TURN] = contact.ring_turn(g[0], g[2], row[n : 2 * n])
    for k in range(n):
        work[k, columns + PIN_X], work[k, columns + PIN_Y] = contact.placed(g[2], g[1], k, row[k], row[n + k])
        for d in range(2):
            work[k, columns + LAST_ANGLE + 3 * d] = np.inf  # no contact yet
        size = math.sqrt(row[k] * row[k] + row[n + k] * row[n + k]) + abs(shift)
        work[k, columns + PLACE_BOUND] = size * (1.0 + 1e-9) if size > 0.0 else 0.0
        nearer = contact.inward(row[k], row[n + k], shift, g[3], g[6])
        work[k, columns + PLACE_INWARD] = nearer * (1.0 + 1e-9) if size > 0.0 else 0.0
        last[RING_MOVED] = max(last[RING_MOVED], size)
    if row.size > 2 * n + 1:
        for j in range(n_cs):
            bore = work[n + j]
            for i in range(4):  # bore radial, tangential, its pin's radial, tangential
                bore[BORE_RADIAL + i] = row[2 * n + 1 + i * n_cs + j]
            size = (math.sqrt(bore[BORE_RADIAL] ** 2 + bore[BORE_TANGENTIAL] ** 2)
                    + math.sqrt(bore[PIN_RADIAL] ** 2 + bore[PIN_TANGENTIAL] ** 2) + abs(shift))  # fmt: skip
            bore[BORE_BOUND] = size * (1.0 + 1e-9) if size > 0.0 else 0.0
            last[BORES_MOVED] = max(last[BORES_MOVED], bore[BORE_BOUND])
    elif shift != 0.0:
        for j in range(n_cs):
            work[n + j, BORE_BOUND] = abs(shift) * (1.0 + 1e-9)
        last[BORES_MOVED] = abs(shift)
    return True


@njit(cache=True)
def _room(work, n, z, clearance, with_bores):
    """Whether parts off their places surely fit (else the exact solver judges them): every
    pin's offset on every lobe at least how much nearer the disc it can come
    (:func:`montecarlo.model.contact.inward`; its signed distance to the pin-centre curve then
    stays ≥ 0 with the disc at nominal, so the
    lag limit is not below the lead); every moved bore's clearance at least how far it, its pin
    and the eccentric moved (the disc at nominal then fits every pin)."""
    bound = work.shape[1] - TRAILING + PLACE_INWARD
    for k in range(n):
        w = work[k, bound]
        if w > 0.0:
            for j in range(z):
                if work[k, j] < w:
                    return False
    if with_bores:
        for j in range(clearance.size):
            if work[n + j, BORE_BOUND] > clearance[j]:
                return False
    return True


@njit(cache=True, nogil=True)
def solve_range(tables, bore_tables, delta, ring, places, clearance, with_bores, out, first, last):
    """Figures of samples ``first .. last − 1`` into their rows of ``out`` ``(S, 7)``: ratio
    deviation, λ max, λ min, lost motion [rad], φ0, φ at the first bore contact, status
    (:data:`OK` or why the sample is doubtful). ``delta`` ``(S, z1)`` the lobes' profile
    errors, ``ring`` ``(S, N)`` how much each ring pin's radius falls short, ``places``
    ``(S, 2N + 1 [+ 4 N_cs])`` the parts off their places (:func:`_sample`; ``(S, 0)`` for
    none): the ring pins' radial and tangential displacements, the eccentricity's error,
    then the bores' and the output pins' radial and tangential displacements [mm]. A sample
    with places has no ``φ0`` or ``Δφ`` (NaN: the seed's convention needs the designed
    zero). Without the GIL: threads take slices
    (:func:`montecarlo.numerics.threads.in_slices`)."""
    count = int(tables.grid[1])
    values = np.empty((2, count))
    slots = np.empty((2, count), np.int64)
    xs = np.empty((2, count))
    angles = np.empty((2, MAX_SWITCHES))
    switch_values = np.empty((2, MAX_SWITCHES))
    n, z = ring.shape[1], delta.shape[1]
    lobe_error = np.empty((n + tables.bore_angles.shape[1] + 1, z + TRAILING))
    levels = np.empty((n, z, 2), np.int64)
    hidden = np.empty((2, count, HIDDEN_PINS), np.int64)
    for s in range(first, last):
        placed = _sample(tables, delta, ring, places, s, lobe_error)
        if placed and not _room(lobe_error, n, z, clearance[s], with_bores):
            out[s, 6] = CROWDED
            continue
        hidden[:] = -1
        _lobe_levels(lobe_error, tables.grid[4], tables.pairs, levels)
        status, deviation, lag_switches, peak = _lag(
            tables, lobe_error, levels, values[0], slots[0], hidden, xs[0], angles[0], switch_values[0]
        )
        if status != OK:
            out[s, 6] = status
            continue
        out[s, 0] = deviation
        out[s, 1] = max(values[0, 1 : count - 1].max(), peak)
        out[s, 2] = _lag_minimum(tables, slots[0], lobe_error, values[0])
        if with_bores:
            status, out[s, 3] = _lost_motion(
                tables,
                bore_tables,
                lobe_error,
                levels,
                clearance[s],
                slots,
                hidden,
                values,
                xs,
                angles,
                switch_values,
                lag_switches,
            )
            if status != OK:
                out[s, 6] = status
                continue
            if placed:
                out[s, 4], out[s, 5] = np.nan, np.nan
                out[s, 6] = OK
                continue
            out[s, 4], out[s, 5] = _backlash(tables, lobe_error, clearance[s], slots[0], hidden, values[0])
            if math.isnan(out[s, 5]):
                out[s, 6] = JUMP
                continue
        out[s, 6] = OK
