"""Fast path of the loaded drive (docs/model.md §8.6): tabulated contacts, compiled balances.

The reference (:mod:`montecarlo.model.loaded`) solves every ring pin's exact contact at
every input angle of a sample; here they come from tables built once per drive and load:

* **Tables.** On the reference's grid (``angles_per_pitch`` input angles a pitch over one
  turn) pin ``k`` at grid angle ``a`` touches one lobe in each direction, and its disc
  rotation depends on that lobe's profile error ``δ`` alone; one pitch serves the whole
  turn (at ``φ1 + 2π/N`` pin ``k + 1`` is where pin ``k`` was, one lobe on). Each contact is
  tabulated at ``LEVELS + 1`` error levels: ``μ`` (``λ`` in the lag direction, ``−λ`` in
  the lead, so that it grows with ``δ``), its lever arm ``a`` and its contact law's
  coefficient. Between levels ``μ`` is the cubic Hermite interpolant with the exact slope
  ``dμ/dδ = 1/a`` (docs/model.md §8.1), the arm and the coefficient are linear.
* **Pruning.** A pin can carry only if its gap is below the turn at which any one contact
  alone would carry the largest torque of the direction. With the levels either side of
  each lobe's error bounding ``μ`` from below and above, and that single-contact turn
  tabulated per level (one record of four numbers per contact and level, read at once), the
  pins that cannot carry are dropped by one read each, in the order of their ``μ`` at no error
  (the screen stops at the first above the bound so far); some three to fifteen of the
  forty-four of the Table 1 drive are interpolated.
* **Balances.** The disc's turn is one Newton iteration on the whole system (the turn and
  every contact's force together: each step moves each force by one Newton step of its
  own law and the turn by the torque's residual), from the piecewise-linear solution with
  secant stiffnesses, safeguarded by a bracket; the bores likewise, with each bore's range
  of output angle from the bores' phases tabulated at zero disc rotation and expanded to
  second order in the disc's small rotation.

* **Places.** A ring pin off its place by at most ``w`` relative to the disc's centre has its
  ``μ`` between the designed contact's at ``δ − w`` and ``δ + w``: the tables reach
  ``profile_limit + place_limit``, the screen reads such a pin's lower bound at ``δ − w`` (less
  nearer for a pin moved out, :func:`montecarlo.model.contact.inward`), and
  the pins it cannot drop are solved exactly, as the reference solves them, with their own arm
  and curvature; bores, their pins and the eccentric off their places from their centres.

A sample the fast path cannot vouch for (a balance that does not converge, a contact loaded
past the contact formula, no contact, parts off their places that may not fit) is flagged and
handed to the reference. Every run also
re-solves a sample of the rest with the reference (:mod:`montecarlo.mc.audit`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model import contact
from ..model.envelope import contact_lobe
from ..model.geometry import Drive
from ..model.kinematics import ARCMIN_PER_RAD, ARCSEC_PER_RAD
from ..model.loaded import CARRYING, FIGURES, Load, contact_arm, law_coefficients, ring_contacts, solve_loaded_or_nan
from ..model.places import ROOM, Placement
from ..numerics.threads import in_slices
from .solver import bore_phases, place_array, tabulated_errors

ANGLES_PER_PITCH = 4  # input angles per ring-pin pitch: the reference's grid
LEVELS = 512  # profile-error levels of the tables (128 left 9e-5 in a loaded TE; 512: 1e-7 at most)
_ITERATIONS = 60  # of one balance
TOLERANCE = 1e-10  # relative, of the turn (and of the torque, for the residual and every force's moment)
OK, OVERLOAD, NO_CONVERGENCE, NO_CONTACT, CROWDED = 0, 1, 2, 3, 4
STATUS = {OVERLOAD: "contact past the line-contact formula", NO_CONVERGENCE: "balance did not converge",
          NO_CONTACT: "no ring pin can carry",
          CROWDED: "parts off their places that may not fit, or a pin on a lobe the tables do not have"}  # fmt: skip
# Widens the single-contact turn of the tables' pruning where pins may be off their places: such
# a pin's own arm and curvature change that turn by parts in 10⁴ (w against e·z1), far inside 1.5.
_PLACE_MARGIN = 1.5
_COLUMNS = 8  # kernel output: LM, stiffness, TE max, TE min, F max, pins min, pins max, status


class LoadedSolver:
    """Tabulated loaded figures (:data:`montecarlo.model.loaded.FIGURES`) of one drive and load.

    Parameters
    ----------
    drive : Drive
    load : Load
    profile_limit : float
        Largest profile error any lobe will have [mm].
    angles_per_pitch : int
        Input angles per ring-pin pitch over one turn: the reference's grid.
    place_limit : float
        Largest distance a ring pin will sit off its place relative to the disc's centre (its
        own displacement and the eccentricity's error) [mm]: the tables then reach
        ``profile_limit + place_limit``, which bounds such a pin's contact from above.
    """

    def __init__(
        self,
        drive: Drive,
        load: Load,
        profile_limit: float,
        angles_per_pitch: int = ANGLES_PER_PITCH,
        place_limit: float = 0.0,
    ):
        if not profile_limit > 0:
            raise ValueError("profile_limit must be positive")
        if not place_limit >= 0:
            raise ValueError("place_limit must not be negative")
        self.drive, self.load = drive, load
        self.profile_limit = float(profile_limit)
        self.place_limit = float(place_limit)
        self.angles_per_pitch = angles_per_pitch
        self.parallel = True
        self._build()

    def _build(self) -> None:
        drive, load, per_pitch = self.drive, self.load, self.angles_per_pitch
        n = drive.ring_pins
        rows = n * per_pitch
        self.spacing = 2 * np.pi / rows
        base = np.arange(per_pitch) * self.spacing
        # A pin off its place by w has its contact between the designed pin's at δ − w and
        # δ + w (docs/model.md §7.2): the tables reach that far beyond the largest error (below
        # the smallest, δ − w < 0, the fast path hands the sample to the reference).
        high = self.profile_limit + self.place_limit
        levels = np.linspace(0.0, high, LEVELS + 1)
        shape = (2, per_pitch, n, LEVELS + 1)
        mu, arm, coefficient = np.empty(shape), np.empty(shape), np.empty(shape)
        linear = load.contact_law == "linear"
        for d, direction in enumerate((1, -1)):
            for i, level in enumerate(levels):
                rotation, a, radius = ring_contacts(drive, base, np.full(drive.z1, level), direction)
                mu[d, ..., i] = direction * rotation
                arm[d, ..., i] = a
                if linear:
                    coefficient[d, ..., i] = 1.0 / load.contact_stiffness_n_per_mm
                else:
                    coefficient[d, ..., i] = law_coefficients(load, np.full(radius.shape, drive.pin_radius), radius)[0]
        b_law = 0.0 if linear else float(law_coefficients(load, np.array([1.0]), np.array([1.0]))[1][0])
        # The turn at which one contact alone carries the direction's largest torque: its
        # gap plus this, which bounds the turn from above (every other contact helps).
        largest = np.array([load.rated_torque_nm, load.test_torque])[:, None, None, None] * 1000.0
        with np.errstate(divide="ignore", invalid="ignore"):
            force = np.where(arm > 0, largest / arm, np.inf)
            w = force * (coefficient - b_law * np.log(force))
            top = np.inf if linear else np.exp(coefficient / b_law - 1.0)
            alone = np.where((arm > 0) & (force < top) & np.isfinite(mu), w / arm, np.inf)
        spread = np.maximum(alone[..., :-1], alone[..., 1:])
        # A pin can carry only if its lowest μ (at no error) is below the bound that some
        # contact guarantees at any error of its lobe (at the largest, μ being monotone):
        # per direction and angle of the pitch, whose rows every pitch repeats, pins one on.
        # A pin off its place has its own arm and curvature: its single-contact bound is widened.
        widened = spread[..., -1] * (_PLACE_MARGIN if self.place_limit > 0 else 1.0)
        guaranteed = np.where(np.isfinite(spread[..., -1]), mu[..., -1] + widened, np.inf).min(axis=-1)
        alive = (mu[..., 0] <= guaranteed[..., None] + 1e-12) & np.isfinite(mu).any(axis=-1) & (arm > 0).any(axis=-1)
        count = alive.sum(axis=-1)  # (2, P)
        angles = np.arange(rows) * self.spacing
        every = np.stack(
            [contact_lobe(drive, angles[:, None], np.arange(n)[None, :], direction) for direction in (1, -1)]
        )
        # Per direction and grid angle, the pins that can carry: their row in the flat tables
        # ((direction, angle in the pitch, base pin)) and the lobe they touch there.
        width = int(count.max())
        ids = np.zeros((2, rows, width), np.int64)
        lobes = np.zeros((2, rows, width), np.int64)
        pins = np.zeros((2, rows, width), np.int64)
        for d in range(2):
            for row in range(rows):
                b, turn = row % per_pitch, row // per_pitch
                base = np.flatnonzero(alive[d, b])
                ids[d, row, : base.size] = (d * per_pitch + b) * n + base
                pins[d, row, : base.size] = (base + turn) % n
                lobes[d, row, : base.size] = every[d, row, (base + turn) % n]
        if drive.output is not None:
            out = drive.output
            phases = np.ascontiguousarray(np.stack(bore_phases(drive, angles), axis=-1))  # (A, N_cs, 6)
            self.bore_angles = np.ascontiguousarray([np.cos(out.bore_angles), np.sin(out.bore_angles)])
            bore_a, _ = (
                law_coefficients(load, np.array([out.output_pin_diameter / 2]), np.array([-out.bore_diameter / 2]))
                if not linear
                else (np.array([1.0 / load.contact_stiffness_n_per_mm]), None)
            )
            bore_coefficient, radius = float(bore_a[0]), out.bolt_circle_diameter / 2
        else:
            phases, bore_coefficient, radius = np.zeros((1, 1, 6)), 0.0, 1.0
            self.bore_angles = np.zeros((2, 1))
        # One record per contact and level, (μ, arm, coefficient, the single-contact bound's
        # turn beyond the level: μ at the next level plus the spread), read together.
        flat = (-1, LEVELS + 1)
        mu, arm, coefficient = mu.reshape(flat), arm.reshape(flat), coefficient.reshape(flat)
        records = np.empty((mu.shape[0], LEVELS + 1, 4))
        records[..., 0], records[..., 1], records[..., 2] = mu, arm, coefficient
        records[:, :-1, 3] = mu[:, 1:] + np.nan_to_num(spread, nan=np.inf).reshape(-1, LEVELS)
        records[:, -1, 3] = np.inf
        # Each (direction, grid angle)'s candidates in the order of their μ at no error, below
        # which no error takes them: the screen stops at the first above the bound so far.
        nominal = np.full((2, rows, width), np.inf)
        pair = np.zeros((2, rows, width), np.int64)  # the (pin, lobe) pair: pin·z1 + lobe
        for d in range(2):
            for row in range(rows):
                c = count[d, row % per_pitch]
                order = np.argsort(records[ids[d, row, :c], 0, 0], kind="stable")
                ids[d, row, :c] = ids[d, row, :c][order]
                nominal[d, row, :c] = records[ids[d, row, :c], 0, 0]
                pair[d, row, :c] = (pins[d, row, :c] * drive.z1 + lobes[d, row, :c])[order]
        self.tables = (np.ascontiguousarray(records), ids, count.astype(np.int64), pair, nominal, phases)
        rated = load.rated_torque_nm * 1000.0
        # The hertz law's A of a pin off its place, from its contact's curvature
        # (law_coefficients, in the kernels): A = c/(πb)·(size − 2 ln(4ρ/(πbE*))).
        c = (1.0 - load.poisson_ratio**2) / load.youngs_modulus_mpa
        width = np.pi * load.face_width_mm
        self.parameters = np.array([
            self.spacing, per_pitch, n, drive.z1, high / LEVELS, LEVELS, b_law, bore_coefficient,
            radius, drive.eccentricity, load.test_torque * 1000.0, rated / 2, rated,
            drive.pin_radius, drive.pin_circle_radius, 0.0 if linear else c / width, width / (2.0 * c),
            1.0 / load.contact_stiffness_n_per_mm if linear else 0.0,
        ], dtype=float)  # fmt: skip

    def solve(
        self,
        profile_error: np.ndarray,
        bore_error: np.ndarray | None = None,
        *,
        ring_error: np.ndarray | None = None,
        placement: Placement | None = None,
        fallback: bool = True,
    ) -> dict:
        """The loaded figures of each sample, as :func:`montecarlo.model.loaded.solve_loaded`
        gives them, and ``loaded_exact`` (True where the reference gave them).

        ``profile_error`` ``(S, z1)``, ``bore_error`` ``(S, N_cs)`` beyond the designed
        clearance and ``ring_error`` ``(S, N)`` [mm], every offset a pin meets on a lobe in
        ``[0, profile_limit]``; ``placement``, parts off their places (a ring pin within
        ``place_limit`` of its place relative to the disc's centre). A sample the reference
        cannot solve either (a contact past the line-contact formula, parts that do not fit)
        has NaN figures.
        """
        drive = self.drive
        delta, ring = tabulated_errors(profile_error, drive.z1, self.profile_limit, ring_error, drive.ring_pins)
        s = delta.shape[0]
        bores = drive.output is not None
        if bores:
            errors = np.zeros((s, drive.output.output_pins)) if bore_error is None else np.asarray(bore_error, float)
            if errors.shape != (s, drive.output.output_pins) or not np.isfinite(errors).all():
                raise ValueError(f"bore_error must be finite, of shape ({s}, {drive.output.output_pins})")
            clearance = np.ascontiguousarray(errors + drive.designed_bore_clearance)
        else:
            errors, clearance = None, np.zeros((s, 1))
        places, _ = place_array(drive, placement, s, bores, self.place_limit)
        out = np.full((s, _COLUMNS), np.nan)
        arrays = (*self.tables, self.parameters, self.bore_angles, delta, ring, places, clearance, bores)

        def part(first: int, last: int) -> None:
            _solve_range(*arrays, out, np.int64(first), np.int64(last))

        if self.parallel:
            in_slices(part, s, minimum=4)
        else:
            part(0, s)
        result = {
            "loaded_lost_motion_arcmin": out[:, 0] * ARCMIN_PER_RAD,
            "torsional_stiffness_nm_per_arcmin": out[:, 1] / ARCMIN_PER_RAD,
            "loaded_te_pp_arcsec": (out[:, 2] - out[:, 3]) * ARCSEC_PER_RAD,
            "max_pin_force_n": out[:, 4],
            "pins_in_contact_min": out[:, 5],
            "pins_in_contact_max": out[:, 6],
        }
        doubtful = out[:, 7] != OK
        rows = np.flatnonzero(doubtful)
        if rows.size:  # by the reference, or NaN where it cannot either
            exact = (
                solve_loaded_or_nan(
                    drive,
                    delta[rows],
                    None if errors is None else errors[rows],
                    self.load,
                    self.angles_per_pitch,
                    None if ring_error is None else ring[rows],
                    None if placement is None else placement[rows],
                )
                if fallback
                else {name: np.nan for name in FIGURES}
            )
            for name in FIGURES:
                result[name][rows] = exact[name]
        result["loaded_exact"] = doubtful
        result["loaded_status"] = out[:, 7].astype(np.int64)
        return result


# --------------------------------------------------------------------------- kernels


@njit(cache=True, inline="always", error_model="numpy")
def _balance(n, gap, arm, coefficient, b_law, torque, force, logs):
    """The turn ``ψ`` beyond the first contact at which contacts ``0 .. n − 1`` (in the
    order of their gaps, the first's 0) carry ``torque`` [N·mm], ``Σ a_k F_k = T`` with
    ``a_k (ψ − g_k) = F_k (A_k − B ln F_k)`` (``B = 0``: the linear law, ``F = w/A``), and
    its status, from the piecewise-linear balance with secant stiffnesses. Out: ``force``,
    each contact's force [N] at the turn, and ``logs``, their logs (where positive)."""
    # Any one contact alone carrying the torque bounds the turn from above (every other
    # contact helps); only the contacts whose gaps lie below that bound can carry.
    high = np.inf
    alone_force, alone_log = 0.0, 0.0
    for k in range(min(n, 3)):
        if gap[k] >= high:
            break
        if arm[k] <= 0.0:
            continue
        f = torque / arm[k]
        log_f = math.log(f) if b_law != 0.0 else 0.0
        if coefficient[k] - b_law - b_law * log_f <= 0.0:
            continue  # this one alone would be past the formula
        bound = gap[k] + f * (coefficient[k] - b_law * log_f) / arm[k]
        if bound < high:
            high, alone_force, alone_log = bound, f, log_f
    if not math.isfinite(high):
        return np.nan, NO_CONTACT if n == 0 or arm[0] <= 0.0 else OVERLOAD
    m = 0
    while m < n and gap[m] < high:
        m += 1
    for k in range(m, n):
        force[k] = 0.0
    n = m
    if n == 1:  # one contact carries it all
        force[0], logs[0] = alone_force, alone_log
        return high, OK
    reference = 0.0
    for k in range(n):
        reference = max(reference, arm[k])
    log_reference = math.log(torque / reference)  # a typical force's log: a heavy contact's
    psi = 0.0
    # Piecewise linear with secant stiffnesses a²/(A − B ln F), the contacts taken in
    # the order of their gaps; twice: with a typical force, then with each contact's.
    for k in range(n):
        logs[k] = log_reference
    for sweep in range(1 if b_law == 0.0 else 2):
        stiff = 0.0
        moment = 0.0
        for k in range(n):
            s = arm[k] * arm[k] / (coefficient[k] - b_law * logs[k])
            stiff += s
            moment += s * gap[k]
            if stiff <= 0.0:  # a pin on the line of centres carries nothing
                continue
            psi = (torque + moment) / stiff
            if k + 1 == n or gap[k + 1] >= psi:
                break
        if sweep == 0 and b_law != 0.0:
            for k in range(n):
                w = arm[k] * (psi - gap[k])
                if w > 0.0:
                    logs[k] = math.log(w / (coefficient[k] - b_law * logs[k]))
    for k in range(n):
        w = arm[k] * (psi - gap[k])
        if w > 0.0:
            force[k] = w / (coefficient[k] - b_law * logs[k])
            logs[k] = math.log(force[k])
        else:
            force[k] = 0.0
    low = 0.0
    for _ in range(_ITERATIONS):
        total = 0.0
        slope = 0.0
        worst = 0.0
        for k in range(n):
            w = arm[k] * (psi - gap[k])
            if w <= 0.0 or arm[k] <= 0.0:
                force[k] = 0.0
                continue
            if b_law == 0.0:
                f = w / coefficient[k]
                c = coefficient[k]
            else:
                f = force[k]
                steps = 1
                if f > 0.0:
                    log_f = logs[k]
                else:  # a contact that closes now: its force from scratch
                    f = w / (coefficient[k] - b_law * log_reference)
                    log_f = math.log(f)
                    steps = 3
                for _ in range(steps):
                    c = coefficient[k] - b_law - b_law * log_f  # dw/dF
                    if c <= 0.0:
                        return psi, OVERLOAD  # past the formula's largest approach
                    new = f - (f * (coefficient[k] - b_law * log_f) - w) / c
                    if not new > 0.0:  # far off (a contact just closing): a fixed-point step, which contracts
                        new = w / (coefficient[k] - b_law * log_f)
                    x = (new - f) / f
                    # The moment's error left after this step, ~ its change times the relative
                    # change (a Newton step squares the error) [N·mm].
                    change = abs(new - f) * arm[k] * min(1.0, abs(x))
                    if abs(x) < 1e-3:  # the log's series: a force moves little once it is close
                        log_f += x * (1.0 - x * (0.5 - x * (1.0 / 3.0 - 0.25 * x)))
                    else:
                        log_f = math.log(new)
                    f = new
                worst = max(worst, change)
                logs[k] = log_f
            force[k] = f
            total += arm[k] * f
            slope += arm[k] * arm[k] / c
        residual = total - torque
        if worst < 0.5 * abs(residual):  # the forces' own error cannot change the residual's sign
            if residual > 0.0:
                high = min(high, psi)
            else:
                low = max(low, psi)
        # Below every gap (no contact carries yet) the turn grows; else Newton's step.
        step = residual / slope if slope != 0.0 else (-psi if psi > 0.0 else -1e-9)
        new = psi - step
        if (
            abs(step) <= TOLERANCE * abs(new) + 1e-30 or abs(residual) <= TOLERANCE * torque
        ) and worst <= TOLERANCE * torque:
            if b_law != 0.0:
                # As the reference refuses it: a contact within 1 % of the formula's largest
                # approach B·F*, F* = exp(A/B − 1); w/(B·F*) = u(1 − ln u), u = F/F*.
                for k in range(n):
                    if force[k] > 0.0 and logs[k] > coefficient[k] / b_law - 4.0:
                        u = math.exp(logs[k] - (coefficient[k] / b_law - 1.0))
                        if u * (1.0 - math.log(u)) >= 0.99:
                            return new, OVERLOAD
            return new, OK
        if not (low <= new <= high):
            new = 0.5 * (low + high) if math.isfinite(high) else 2.0 * max(psi, low) + 1e-12
        psi = new
    return psi, NO_CONVERGENCE


@njit(cache=True, inline="always", error_model="numpy")
def _output(phases, row, lam, reach, radius, side, coefficient, b_law, torque, n_bores, gap, arm, law, force, logs):
    """Output angle from nominal [rad] with the disc at ``λ`` [rad] from nominal, the
    flange loaded by ``torque`` [N·mm] in the direction ``side`` (+1: the bores' upper
    limits bind); and the balance's status.

    Each bore allows the flange ``m ± h`` relative to the disc (docs/model.md §5.2), with
    ``sin²(h/2) = (c² − g²)/(4r(r + g))`` (``c`` the bore's reach, ``e`` plus its
    clearance; ``g = |A_j| − r``), and its contact's lever arm about the output axis is
    ``d|A_j − P_j|/dψ = (r + g)·r·sin h / c``."""
    first = np.inf if side > 0 else -np.inf
    for j in range(n_bores):
        p = phases[row, j]
        m = p[0] - lam * (p[1] - 0.5 * lam * p[2])  # the phase is w − λ
        g = p[3] - lam * (p[4] - 0.5 * lam * p[5])
        c = reach[j]
        share = (c - g) * (c + g) / (4.0 * radius * (radius + g))
        if share <= 0.0:
            half, sine = 0.0, 0.0
        elif share >= 1.0:
            half, sine = math.pi, 0.0
        else:
            x = math.sqrt(share)
            if x < 0.1:  # asin's series, exact to 1e-13 here
                x2 = share
                half = (
                    2.0 * x * (1.0 + x2 * (1.0 / 6.0 + x2 * (3.0 / 40.0 + x2 * (5.0 / 112.0 + x2 * (35.0 / 1152.0)))))
                )
            else:
                half = 2.0 * math.asin(x)
            sine = 2.0 * x * math.sqrt(1.0 - share)
        own = m + side * half
        gap[j] = own
        first = min(first, own) if side > 0 else max(first, own)
        arm[j] = (radius + g) * radius * sine / c
        law[j] = coefficient
    turn, status = _carry(n_bores, first, side, gap, arm, law, b_law, torque, force, logs)
    return lam + first + side * turn, status


@njit(cache=True, inline="always", error_model="numpy")
def _carry(n_bores, first, side, gap, arm, law, b_law, torque, force, logs):
    """The flange's turn beyond its first bore contact ``first`` that carries ``torque``
    (:func:`_balance`), each bore's own contact angle in ``gap`` and its arm in ``arm``."""
    # In the order of their gaps (insertion: eight or so bores).
    for j in range(n_bores):
        g, a = side * (gap[j] - first), arm[j]
        i = j
        while i > 0 and gap[i - 1] > g:
            gap[i], arm[i] = gap[i - 1], arm[i - 1]
            i -= 1
        gap[i], arm[i] = g, a
    return _balance(n_bores, gap, arm, law, b_law, torque, force, logs)


@njit(cache=True, inline="always", error_model="numpy")
def _output_placed(placed, phi, lam, reach, side, coefficient, b_law, torque, n_bores, centre, z1, gap, arm, law,
                   force, logs):  # fmt: skip
    """:func:`_output` with the bores, their pins or the eccentric off their places, from the
    as-built centres (``placed``: each bore's centre on the disc, its pin's on the flange and
    that pin's distance from the output axis; the disc's centre ``centre`` from the input
    axis), as :func:`montecarlo.model.mechanism.bore_limits` has them: bore ``j`` allows
    ``m ± h``, ``cos h = (|A|² + |P|² − c²)/(2|A||P|)``, and its contact's lever arm about the
    output axis is ``|A||P| sin h / c``. CROWDED where a bore holds its pin at no angle."""
    disc = lam - phi / z1
    cd, sd = math.cos(disc), math.sin(disc)
    ox, oy = centre * math.cos(phi), centre * math.sin(phi)
    first = np.inf if side > 0 else -np.inf
    for j in range(n_bores):
        bx, by, px, py, length = placed[j, 0], placed[j, 1], placed[j, 2], placed[j, 3], placed[j, 4]
        ax, ay = ox + cd * bx - sd * by, oy + sd * bx + cd * by  # A_j = O2 + Rot(φ2) b_j
        distance = math.sqrt(ax * ax + ay * ay)
        g = distance - length
        c = reach[j]
        share = (c - g) * (c + g) / (4.0 * distance * length)  # sin²(h/2), the law of cosines
        if 1.0 - 2.0 * share > 1.0 + 1e-12:  # as the reference's strict bores
            return np.nan, CROWDED
        share = min(max(share, 0.0), 1.0)
        x = math.sqrt(share)
        half, sine = 2.0 * math.asin(x), 2.0 * x * math.sqrt(1.0 - share)
        own = math.atan2(ay * px - ax * py, ax * px + ay * py) + phi / z1 - lam + side * half
        gap[j] = own
        first = min(first, own) if side > 0 else max(first, own)
        arm[j] = distance * length * sine / c
        law[j] = coefficient
    turn, status = _carry(n_bores, first, side, gap, arm, law, b_law, torque, force, logs)
    return lam + first + side * turn, status


@njit(cache=True, inline="always", error_model="numpy")
def _alone(arm, coefficient, b_law, torque):
    """The turn beyond a contact's gap at which it alone carries ``torque`` (∞ where it
    cannot: no arm, or past the line-contact formula)."""
    if not arm > 0.0:
        return np.inf
    f = torque / arm
    if b_law == 0.0:
        return f * coefficient / arm
    log_f = math.log(f)
    if coefficient - b_law - b_law * log_f <= 0.0:
        return np.inf
    return f * (coefficient - b_law * log_f) / arm


@njit(cache=True, inline="always", error_model="numpy")
def _pin_placed(parameters, d, phi, k, offsets, pin_x, pin_y, centre, turn, last, trig):
    """The exact contact of ring pin ``k`` off its place at input angle ``phi``
    (:func:`montecarlo.model.contact.placed_valley`, the reference's), warm-started from its
    last one: ``μ``, the contact's lever arm, its law's coefficient ``A`` (of the profile's
    curvature there, as :func:`montecarlo.model.loaded.law_coefficients`), the lobe met and
    whether it touches at all. ``trig``: the cosine and sine of ``φ1`` and ``φ1/z1``."""
    n, z1, e = parameters[2], parameters[3], parameters[9]
    rp, r = parameters[13], parameters[14]
    direction = 1 if d == 0 else -1
    start = np.nan
    if abs(phi - last[d, k, 2]) <= 2.0 * parameters[0]:  # the last contact's, moved on
        start = last[d, k, 0] + last[d, k, 1] * (phi - last[d, k, 2])
    result, lobe = contact.placed_valley(z1, n, r, e, direction, phi, k, offsets[k], 0.0, pin_x[k], pin_y[k], centre,
                                         start, trig[0], trig[1], trig[2], trig[3], turn)  # fmt: skip
    if not result[2] or not math.isfinite(result[0]):
        return np.inf, 0.0, 0.0, lobe, False
    last[d, k, 0], last[d, k, 1], last[d, k, 2] = result[3], result[4], phi
    arm, curvature = contact_arm(n, r, e, rp, result[3], offsets[k, lobe])
    if math.isnan(arm):
        arm = 0.0
    curvature = r if math.isnan(curvature) else min(max(curvature, -r), r)
    if parameters[15] == 0.0:  # the linear law
        coefficient = parameters[17]
    else:
        relative = 1.0 / (1.0 / rp + 1.0 / curvature)
        size = 2.0 * math.log(4.0 * rp) - 1.0 + 2.0 * math.log(4.0 * abs(curvature)) - 1.0
        coefficient = parameters[15] * (size - 2.0 * math.log(4.0 * relative / parameters[16]))
    return direction * result[0], arm, coefficient, lobe, True


@njit(cache=True, inline="always", error_model="numpy")
def _placing(parameters, bore_angles, places, s, n, n_bores, pin_x, pin_y, bound, bores, bore_bound):
    """Sample ``s``'s parts off their places (``places`` row ``s`` in the layout of
    :func:`montecarlo.fast.solver.place_array`, or none): each ring pin's centre
    and how much nearer the disc's profile it can come (``bound``, 0 in place:
    :func:`montecarlo.model.contact.inward`, at most how far it moved), each bore's
    centre on the disc, its pin's on the flange and how far the three moved in all. Returns
    whether any part moved, the disc centre's distance from the input axis, the ring's turn
    and whether the bores must be solved from their centres."""
    e, r, radius = parameters[9], parameters[14], parameters[8]
    if places.shape[1] == 0:
        return False, e, 0.0, False
    row = places[s]
    moved = False
    for i in range(row.size):
        moved |= row[i] != 0.0
    if not moved:
        return False, e, 0.0, False
    shift = row[2 * n]  # the eccentricity's error
    for k in range(n):
        pin_x[k], pin_y[k] = contact.placed(r, parameters[2], k, row[k], row[n + k])
        nearer = contact.inward(row[k], row[n + k], shift, e, parameters[13])  # its lower bound's offset: δ − this
        # Positive for every pin that moved (its contacts are exact), however little it comes nearer.
        moved_pin = row[k] != 0.0 or row[n + k] != 0.0 or shift != 0.0
        bound[k] = max(nearer * (1.0 + 1e-9), 1e-300) if moved_pin else 0.0
    has_bores = row.size > 2 * n + 1
    for j in range(n_bores):
        c, si = bore_angles[0, j], bore_angles[1, j]
        br = row[2 * n + 1 + j] if has_bores else 0.0
        bt = row[2 * n + 1 + n_bores + j] if has_bores else 0.0
        pr = row[2 * n + 1 + 2 * n_bores + j] if has_bores else 0.0
        pt = row[2 * n + 1 + 3 * n_bores + j] if has_bores else 0.0
        bores[j, 0], bores[j, 1] = (radius + br) * c - bt * si, (radius + br) * si + bt * c
        bores[j, 2], bores[j, 3] = (radius + pr) * c - pt * si, (radius + pr) * si + pt * c
        bores[j, 4] = math.sqrt(bores[j, 2] ** 2 + bores[j, 3] ** 2)
        bore_bound[j] = math.sqrt(br * br + bt * bt) + math.sqrt(pr * pr + pt * pt) + abs(shift)
    turn = contact.ring_turn(parameters[3], r, row[n : 2 * n])
    return True, e + shift, turn, shift != 0.0 or has_bores


@njit(cache=True, nogil=True, error_model="numpy")  # a 0/0 is a NaN, flagged, never an exception
def _solve_range(records, ids, count, pair, nominal, phases, parameters, bore_angles, delta, ring, places, clearance,
                 with_bores, out, first, last):  # fmt: skip
    """Loaded figures of samples ``first .. last − 1`` into ``out`` (see ``_COLUMNS``)."""
    per_pitch, n = int(parameters[1]), int(parameters[2])
    step, levels, b_law, bore_coefficient = parameters[4], int(parameters[5]), parameters[6], parameters[7]
    radius, e, z1 = parameters[8], parameters[9], parameters[3]
    torques = parameters[10:13]  # test, rated / 2, rated [N·mm]
    rows = n * per_pitch
    n_bores = clearance.shape[1]
    z = delta.shape[1]
    level = np.empty(n * z, np.int64)  # of the offset each pin meets on each lobe, by pair
    share = np.empty(n * z)
    cand_mu, cand_arm, cand_law, cand_gap, below = np.empty(n), np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    force, logs = np.empty(n), np.empty(n)
    angle = np.empty(4)  # output at +T_test, −T_test, T_r / 2, T_r
    reach = np.empty(n_bores)
    bore_gap, bore_arm, bore_law = np.empty(n_bores), np.empty(n_bores), np.empty(n_bores)
    bore_force, bore_logs = np.empty(n_bores), np.empty(n_bores)
    # A sample's parts off their places (_placing): pins' centres, how far each moved, their
    # offsets on every lobe, each pin's last exact contact per direction (θ, dθ/dφ1, φ1), the
    # exact arm and coefficient of each candidate, the bores' centres and how far they moved.
    pin_x, pin_y, bound, offsets = np.empty(n), np.empty(n), np.zeros(n), np.empty((n, z))
    last_contact, trig = np.empty((2, n, 3)), np.empty(4)
    exact_arm, exact_law = np.empty(n), np.empty(n)
    placed_bores, bore_bound = np.empty((n_bores, 5)), np.empty(n_bores)
    for s in range(first, last):
        for k in range(n):
            for j in range(z):
                x = (delta[s, j] + ring[s, k]) / step
                lv = min(int(x), levels - 1)
                level[k * z + j] = lv
                share[k * z + j] = x - lv
        for j in range(n_bores):
            reach[j] = e + clearance[s, j]
        play, stiffness, te_max, te_min, force_max = -np.inf, np.inf, -np.inf, np.inf, 0.0
        pins_min, pins_max = n + 1, -1
        status = OK
        moved, centre, turn, bores_moved = _placing(parameters, bore_angles, places, s, n, n_bores, pin_x, pin_y,
                                                    bound, placed_bores, bore_bound)  # fmt: skip
        if moved:
            # Parts that may not fit go to the reference, which judges them: a pin's offset on a
            # lobe below how much nearer it can come, a bore's clearance below how far it and its pin moved.
            last_contact[:, :, 2] = np.inf
            for k in range(n):
                for j in range(z):
                    offsets[k, j] = delta[s, j] + ring[s, k]
                    if bound[k] > 0.0 and offsets[k, j] < bound[k]:
                        status = CROWDED
            for j in range(n_bores):
                if with_bores and bore_bound[j] > clearance[s, j]:
                    status = CROWDED
        for row in range(rows):
            if status != OK:
                break
            phi = row * parameters[0]
            if moved:
                trig[0], trig[1] = math.cos(phi), math.sin(phi)
                trig[2], trig[3] = math.cos(phi / z1), math.sin(phi / z1)
            for d in range(2):
                # Pins that can carry: below the turn at which one contact alone would; in
                # the order of their μ at no error, which no error lowers. A pin off its place by
                # w lies above the designed pin's μ at δ − w (docs/model.md §7.2); those below the
                # bound so far are solved exactly, and each exact contact bounds the turn itself.
                threshold = np.inf
                alive = count[d, row % per_pitch]
                read = 0
                heaviest_torque = torques[2] if d == 0 else torques[0]
                for i in range(alive):
                    if nominal[d, row, i] > threshold + 1e-12:
                        break
                    p = pair[d, row, i]
                    read += 1
                    if moved and bound[p // z] > 0.0:
                        k = p // z
                        lv = min(int((offsets[k, p % z] - bound[k]) / step), levels)
                        low = records[ids[d, row, i], lv, 0]  # ∞: no designed contact there, no bound
                        if math.isfinite(low) and low > threshold + 1e-12:
                            below[i] = np.inf
                            continue
                        mu, a, c, met, exists = _pin_placed(parameters, d, phi, k, offsets, pin_x, pin_y, centre,
                                                            turn, last_contact, trig)  # fmt: skip
                        if exists and met != p % z:
                            status = CROWDED
                            break
                        below[i], exact_arm[i], exact_law[i] = mu, a, c
                        if exists:
                            threshold = min(threshold, mu + _alone(a, c, b_law, heaviest_torque))
                        continue
                    r = records[ids[d, row, i], level[p]]
                    below[i] = r[0]
                    threshold = min(threshold, r[3])
                if status != OK:
                    break
                m_count = 0
                lowest = np.inf
                for i in range(read):
                    y0 = below[i]
                    if not y0 <= threshold + 1e-12:
                        continue
                    if moved and bound[pair[d, row, i] // z] > 0.0:  # exact
                        cand_mu[m_count], cand_arm[m_count], cand_law[m_count] = y0, exact_arm[i], exact_law[i]
                        lowest = min(lowest, y0)
                        m_count += 1
                        continue
                    c = ids[d, row, i]
                    p = pair[d, row, i]
                    lv = level[p]
                    r0, r1 = records[c, lv], records[c, lv + 1]
                    y1 = r1[0]
                    if not math.isfinite(y1):
                        continue  # ends at a lobe tip inside this level: its arm is nil there
                    a0, a1 = r0[1], r1[1]
                    t = share[p]
                    if a0 > 0.0 and a1 > 0.0 and step / a0 < 4.0 * (y1 - y0) and step / a1 < 4.0 * (y1 - y0):
                        t2 = t * t
                        t3 = t2 * t
                        value = ((2 * t3 - 3 * t2 + 1) * y0 + (t3 - 2 * t2 + t) * step / a0
                                 + (-2 * t3 + 3 * t2) * y1 + (t3 - t2) * step / a1)  # fmt: skip
                    else:
                        value = y0 + t * (y1 - y0)
                    cand_mu[m_count] = value
                    cand_arm[m_count] = a0 + t * (a1 - a0)
                    cand_law[m_count] = r0[2] + t * (r1[2] - r0[2])
                    lowest = min(lowest, value)
                    m_count += 1
                if m_count == 0:
                    status = NO_CONTACT
                    break
                for k in range(m_count):  # in the order of their gaps (insertion)
                    g, a, c = cand_mu[k] - lowest, cand_arm[k], cand_law[k]
                    i = k
                    while i > 0 and cand_gap[i - 1] > g:
                        cand_gap[i], cand_arm[i], cand_law[i] = cand_gap[i - 1], cand_arm[i - 1], cand_law[i - 1]
                        i -= 1
                    cand_gap[i], cand_arm[i], cand_law[i] = g, a, c
                sign = 1.0 if d == 0 else -1.0
                for q in range(1 if d == 1 else 3):
                    torque = torques[q]
                    # Each torque from its own piecewise-linear start: 4.4 iterations at T_r, where
                    # the half torque's tangent took 6.7 (it overshoots once more pins close).
                    psi, st = _balance(m_count, cand_gap, cand_arm, cand_law, b_law, torque, force, logs)
                    if st != OK:
                        status = st
                        break
                    lam = sign * (lowest + psi)  # the disc's rotation from nominal
                    if with_bores and bores_moved:
                        value, st = _output_placed(placed_bores, phi, lam, reach, sign, bore_coefficient, b_law, torque,
                                                   n_bores, centre, z1, bore_gap, bore_arm, bore_law, bore_force,
                                                   bore_logs)  # fmt: skip
                    elif with_bores:
                        value, st = _output(phases, row, lam, reach, radius, sign, bore_coefficient, b_law, torque,
                                            n_bores, bore_gap, bore_arm, bore_law, bore_force, bore_logs)  # fmt: skip
                    else:
                        value = lam
                    if st != OK:  # either bores' balance: the reference's to judge
                        status = st
                        break
                    angle[0 if q == 0 and d == 0 else (1 if q == 0 else q + 1)] = value
                    if q == 2:  # pins carrying: above round-off of the largest force
                        heaviest = 0.0
                        for k in range(m_count):
                            heaviest = max(heaviest, force[k])
                        force_max = max(force_max, heaviest)
                        carrying = 0
                        for k in range(m_count):
                            if force[k] > CARRYING * heaviest:
                                carrying += 1
                        pins_min, pins_max = min(pins_min, carrying), max(pins_max, carrying)
                if status != OK:
                    break
            if status != OK:
                break
            if moved and angle[0] - angle[1] < -ROOM:  # parts that stand into each other: the reference's to judge
                status = CROWDED
                break
            play = max(play, angle[0] - angle[1])
            stiffness = min(stiffness, (torques[2] - torques[1]) / 1000.0 / (angle[3] - angle[2]))
            te = angle[3]
            te_max, te_min = max(te_max, te), min(te_min, te)
        out[s, 0], out[s, 1], out[s, 2], out[s, 3] = play, stiffness, te_max, te_min
        out[s, 4], out[s, 5], out[s, 6], out[s, 7] = force_max, pins_min, pins_max, status
