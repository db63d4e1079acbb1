"""The root finders and the golden section, once, for both solvers (docs/model.md §7).

Each kernel is one step of its method, compiled (numba) so that the fast path's kernels
and the exact contact call it on scalars inside their loops, and with an array form for
the exact solver, whose loops run over many cases at once in numpy. The loops, with
their own functions, tolerances and stopping rules, stay with each solver; the step
rules, where an error would make the two solvers disagree, are written here only:

- :func:`safeguarded_step`: Newton, safeguarded by bisection (Numerical Recipes'
  ``rtsafe``, docs/model.md [3] ch. 9): Newton's step where it stays inside the bracket
  and at least halves the step before it, else the bracket's midpoint. A NaN slope (a
  contact that does not exist on one side) means bisection.
- :func:`illinois_step`: a bracketed root without derivatives, the Illinois variant of
  regula falsi ([4]): false position, with the retained end's value halved when the same
  end is kept twice (superlinear where the function is smooth, never stalling).
- :func:`golden_step`: golden-section search for the largest value of a unimodal
  function ([3] ch. 10); the smallest is the largest of the negated function.

:func:`rtsafe` drives :func:`safeguarded_steps` over many roots at once in numpy, only
the roots still moving evaluated (the exact solver's switches and backlash, the loaded
drive's balances).

The exact solver and the fast path stay independent where the audit compares them: each
evaluates its own functions (the exact contact against the fast path's fitted tables),
on its own grid, with its own stopping rule.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

GOLDEN = 0.6180339887498949
"""``(√5 − 1)/2``: the golden section's ratio."""


@njit(cache=True, nogil=True)
def safeguarded_step(x, f, df, xl, xh, previous):
    """One step of safeguarded Newton for a root bracketed by ``f(xl) <= 0 <= f(xh)``.

    ``f`` and ``df`` are the function and its slope at ``x``. Returns ``(new, xl, xh,
    step, newton)``: the next point, the bracket narrowed by ``x``, the length of the step
    taken (the next call's ``previous``) and whether it was Newton's.
    """
    if f < 0.0:
        xl = x
    else:
        xh = x
    new = x - f / df if df != 0.0 else np.nan  # a NaN slope gives NaN: bisection
    newton = math.isfinite(new) and (new - xl) * (new - xh) <= 0.0 and abs(new - x) <= 0.5 * previous
    if not newton:
        new = 0.5 * (xl + xh)
    return new, xl, xh, abs(new - x), newton


@njit(cache=True, nogil=True)
def safeguarded_steps(x, f, df, xl, xh, previous):
    """:func:`safeguarded_step` on arrays, in place: ``x``, ``xl``, ``xh`` and ``previous``
    become the next points, brackets and step lengths."""
    for i in range(x.size):
        x[i], xl[i], xh[i], previous[i], _ = safeguarded_step(x[i], f[i], df[i], xl[i], xh[i], previous[i])


@njit(cache=True, nogil=True)
def false_position(lo, hi, f_lo, f_hi):
    """The regula falsi point of a bracket, or its midpoint where that is not inside."""
    x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo) if f_hi != f_lo else 0.5 * (lo + hi)
    if not lo < x < hi:
        x = 0.5 * (lo + hi)
    return x


@njit(cache=True, nogil=True)
def illinois_step(x, f, lo, hi, f_lo, f_hi, side):
    """Narrow the bracket ``[lo, hi]`` (``f_lo <= 0 < f_hi``) by ``f(x)`` (Illinois).

    ``side`` is the end replaced last (``+1`` hi, ``−1`` lo, 0 none). Returns ``(lo, hi,
    f_lo, f_hi, side)``; the next point is :func:`false_position` of the new bracket.
    """
    if f > 0.0:
        hi, f_hi = x, f
        if side == 1:
            f_lo *= 0.5
        side = 1
    else:
        lo, f_lo = x, f
        if side == -1:
            f_hi *= 0.5
        side = -1
    return lo, hi, f_lo, f_hi, side


@njit(cache=True, nogil=True)
def golden_points(lo, hi):
    """The two inner points of a golden-section bracket, ``c < e``."""
    return hi - GOLDEN * (hi - lo), lo + GOLDEN * (hi - lo)


@njit(cache=True, nogil=True)
def golden_step(lo, hi, c, e, fc, fe):
    """One step of golden-section search for a maximum in ``[lo, hi]``, inner points
    ``c < e`` with values ``fc, fe``.

    Keeps the side holding the larger inner value, and the inner point inside it. Returns
    ``(lo, hi, c, e, fc, fe, left)``: the new bracket and inner points; the one new point,
    ``c`` when ``left`` else ``e``, still needs its value (its entry is the old one).
    """
    if fc >= fe:  # the maximum lies in [lo, e]
        hi, e, fe = e, c, fc
        c = hi - GOLDEN * (hi - lo)
        return lo, hi, c, e, fc, fe, True
    lo, c, fc = c, e, fe
    e = lo + GOLDEN * (hi - lo)
    return lo, hi, c, e, fc, fe, False


@njit(cache=True, nogil=True)
def golden_steps(lo, hi, c, e, fc, fe, left):
    """:func:`golden_step` on arrays, in place; ``left`` (bool) receives which point is new."""
    for i in range(lo.size):
        lo[i], hi[i], c[i], e[i], fc[i], fe[i], left[i] = golden_step(lo[i], hi[i], c[i], e[i], fc[i], fe[i])


def rtsafe(
    fdf: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    lo: np.ndarray,
    hi: np.ndarray,
    x0: np.ndarray,
    xtol: float,
    flo: np.ndarray | None = None,
    fhi: np.ndarray | None = None,
    iterations: int = 200,
) -> tuple[np.ndarray, np.ndarray]:
    """Vectorised Newton safeguarded by bisection, for ``f(lo)·f(hi) <= 0``.

    ``fdf(x, index)`` returns ``f`` and ``df/dx`` at ``x`` for the flat elements
    ``index``; only elements still moving are evaluated. Returns the root, flat, and
    a mask of the elements that converged.
    """
    lo, hi = lo.ravel(), hi.ravel()
    everything = np.arange(lo.size)
    flo = fdf(lo, everything)[0] if flo is None else flo.ravel()
    fhi = fdf(hi, everything)[0] if fhi is None else fhi.ravel()
    lower_is_negative = flo <= 0
    xl = np.where(lower_is_negative, lo, hi)  # f(xl) <= 0
    xh = np.where(lower_is_negative, hi, lo)  # f(xh) >= 0
    x = np.clip(x0.ravel(), np.minimum(lo, hi), np.maximum(lo, hi))
    x = np.where(flo == 0, lo, np.where(fhi == 0, hi, x))
    converged = (flo == 0) | (fhi == 0)
    previous = np.abs(hi - lo)  # last step taken, for the bisection guard
    todo = np.flatnonzero(~converged)
    for _ in range(iterations):
        if todo.size == 0:
            break
        xt = x[todo]
        f, df = fdf(xt, todo)
        new, low, high, step = xt.copy(), xl[todo], xh[todo], previous[todo]
        f, df = np.ascontiguousarray(f, dtype=float), np.ascontiguousarray(df, dtype=float)
        safeguarded_steps(new, f, df, low, high, step)  # a NaN slope means bisection
        xl[todo], xh[todo], previous[todo] = low, high, step
        done = (step <= xtol) | (np.abs(high - low) <= xtol) | (f == 0)
        x[todo] = new
        converged[todo[done]] = True
        todo = todo[~done]
    return x, converged
