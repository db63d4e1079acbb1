"""Exact kinematics of a cycloidal drive with profile and bore errors (docs/model.md §2–5):
the figures of every case.

Array convention, used throughout: cases (samples) first, then input angles, then
ring pins, ``(S, A, K)``. Per-tooth profile errors are ``(S, z1)`` in lobe order,
per-bore clearances ``(S, N_cs)`` in bore order (docs/model.md §1.3 layout).

The contacts and their envelopes are :mod:`montecarlo.model.envelope`'s, the output
mechanism's ranges :mod:`montecarlo.model.mechanism`'s. Here: the ratio's fluctuation and
the transmission error over a cycle (switches solved exactly, the least lag refined), the
paper's backlash phases and the lost motion over a turn, with its narrow peaks and kinks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..numerics.roots import GOLDEN, golden_steps, rtsafe
from .envelope import (
    ANGLE_TOL,
    Envelope,
    SolverError,
    carries_places,
    case_errors,
    centre_distance,
    check_ring_room,
    displaced,
    dot,
    locate_switches,
    offset_range,
    tooth_envelope,
)
from .geometry import Drive
from .mechanism import Mechanism, bore_geometry, output_range
from .places import ROOM, AssemblyError, Placement, as_cases

ARCSEC_PER_RAD = 648000.0 / np.pi
ARCMIN_PER_RAD = 10800.0 / np.pi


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
    least, largest = offset_range(drive, delta)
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
    lead = None  # the cycle's lead envelope, where the room check has it
    if displaced(drive, delta).any():  # a pin or the disc moved into the other: the disc cannot turn
        check_ring_room(drive, delta)
        lead = tooth_envelope(drive, cycle_grid, delta, -1)
        if np.any((lag.rotation - lead.rotation).min(axis=1) < -ROOM):
            raise AssemblyError(
                "ring",
                "the ring pins' places and the eccentricity leave the disc no room: a pin stands into it "
                "(more profile modification, or smaller displacements)",
            )
    switches = locate_switches(drive, cycle_grid, lag, delta, +1)
    deviation = fluctuation_of(lag.rate, z1).max(axis=1)
    if switches.case.size:
        at_switch = fluctuation_of(switches.rates, z1).max(axis=1)
        np.maximum.at(deviation, switches.case, at_switch)

    te_max = lag.rotation.max(axis=1)
    if switches.case.size:
        np.maximum.at(te_max, switches.case, switches.rotation)
    te_min = _refine_min_lag(drive, cycle_grid, lag, delta, periodic=uniform)

    phi0, dphi, lost_motion = np.full(s, np.nan), np.full(s, np.nan), np.full(s, np.nan)
    if drive.output is not None:
        clearance = as_cases(
            0.0 if bore_error is None else bore_error, drive.output.output_pins, "bore_error", s, signed=True
        )
        if clearance.shape[0] != s:
            raise ValueError(f"bore_error has {clearance.shape[0]} cases, profile_error {s}")
        clearance = clearance + drive.designed_bore_clearance
        if np.any(clearance < 0):
            raise ValueError("a bore tighter than its pin's orbit (d_cs + 2e) cannot let the pin turn")
        mechanism = Mechanism.of(drive, clearance, delta, placement)
        # Table 13's convention starts from the designed zero (disc and flange at 0); parts
        # off their places have none: NaN.
        moved = displaced(drive, delta) | mechanism.displaced()
        if not moved.all():
            rest = np.flatnonzero(~moved)
            phi0[rest] = _phase_a(drive, delta[rest])
            dphi[rest] = _phase_b(drive, delta[rest], mechanism[rest], phi0[rest]) - phi0[rest]
        if uniform:
            lost_motion = _lost_motion_uniform(drive, delta, mechanism, lag, grid, lead)
        else:
            # Over one turn (with one turn the cycle is that turn: its grid and envelopes serve).
            if turns == 1:
                turn, turn_lag = cycle_grid, lag
            else:
                turn = _with_tip_events(drive, np.linspace(0.0, 2 * np.pi, n * angles_per_pitch + 1), delta)
                turn_lag, lead = tooth_envelope(drive, turn, delta, +1), None
            if lead is None:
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


def _at_angle(drive: Drive, phi: np.ndarray, delta: np.ndarray, direction: int) -> Envelope:
    """Envelope at one angle per case, ``phi`` (S,)."""
    env = tooth_envelope(drive, phi[:, None], delta, direction)
    return Envelope(env.rotation[:, 0], env.rate[:, 0], env.pin[:, 0])


def _refine_min_lag(drive: Drive, grid: np.ndarray, lag: Envelope, delta: np.ndarray, periodic: bool) -> np.ndarray:
    """Smallest lag over the cycle: the grid minimum refined by golden section."""
    lo, hi = _bracket(np.broadcast_to(grid, lag.rotation.shape), lag.rotation.argmin(axis=1), periodic)
    # A smooth minimum: a bracket of 1e-7 rad leaves an error of order 1e-14 rad.
    return -_golden_max(lambda phi: -tooth_envelope(drive, phi, delta, +1).rotation, lo, hi, 1e-7)


def _phase_a(drive: Drive, delta: np.ndarray) -> np.ndarray:
    """``φ0``: input rotation with the disc held at ``φ2 = 0`` until a tooth touches [rad].

    Root of ``λ_lag(φ1) − φ1/z1`` (docs/model.md §5.1, phase A).
    """
    z1 = drive.z1

    def fdf(phi: np.ndarray, i: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        env = _at_angle(drive, phi, delta[i], +1)
        return env.rotation - phi / z1, env.rate - 1.0 / z1

    lo = np.zeros(delta.shape[0])
    largest = offset_range(drive, delta)[1]
    hi = _expand(fdf, lo, 2 * largest / drive.eccentricity + 1e-9, positive=False)
    phi0, converged = rtsafe(fdf, lo, hi, 0.5 * hi, ANGLE_TOL)
    if not converged.all():
        raise SolverError("phase A (φ0) did not converge")
    # Without profile error a tooth touches at once (λ = 0 up to round-off).
    return np.where((largest == 0) & ~displaced(drive, delta), 0.0, phi0)


def _phase_b(drive: Drive, delta: np.ndarray, mechanism: Mechanism, phi0: np.ndarray) -> np.ndarray:
    """Input angle of the first driving-pin contact, output held, disc driven [rad].

    Root of ``max_j |O2 + Rot(φ2) b_j − p_j| − (e + Δd_j)`` (the seed's eq. 2; ``b_j`` the
    bore's centre on the disc, ``p_j`` the pin's on the flange). A bore that touches its pin
    already at ``φ0`` (no clearance, or one taken up by the parts' places) drives at once.
    """
    z1, e = drive.z1, drive.eccentricity
    nominal, radius = bore_geometry(drive)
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
        dg = dot(gap, dgap) / distance
        return np.take_along_axis(g, j, 1)[:, 0], np.take_along_axis(dg, j, 1)[:, 0]

    everything = np.arange(phi0.size)
    at_once = (clearance.min(axis=1) == 0) & (built == e) & ~mechanism.displaced()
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
        root, converged = rtsafe(part, lo, hi, 0.5 * (lo + hi), ANGLE_TOL)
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
    drive: Drive,
    delta: np.ndarray,
    mechanism: Mechanism,
    lag_cycle: Envelope,
    cycle_grid: np.ndarray,
    lead_cycle: Envelope | None = None,
) -> np.ndarray:
    """Lost motion for a uniform profile error: λ repeats every pitch, so tile the cycle
    (``lead_cycle``: the cycle's lead envelope, if solved already)."""
    n = drive.ring_pins
    turn = np.linspace(0.0, 2 * np.pi, n * (cycle_grid.size - 1) + 1)
    lag = _tile(lag_cycle.rotation, n)
    lead_cycle = tooth_envelope(drive, cycle_grid, delta, -1) if lead_cycle is None else lead_cycle
    lead = _tile(lead_cycle.rotation, n)
    return _lost_motion(drive, delta, mechanism, np.broadcast_to(turn, lag.shape), lag, lead, periodic=True)


def _lost_motion(
    drive: Drive,
    delta: np.ndarray,
    mechanism: Mechanism,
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
    moved = displaced(drive, delta) | mechanism.displaced()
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
        return output_range(drive, phi, nominal + lag_at, mechanism[which], +1) - output_range(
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
