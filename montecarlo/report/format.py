"""How the report writes numbers: significant digits, percentages, micrometres; a missing
value as a dash.
"""

from __future__ import annotations

import math


def num(value, digits: int = 3) -> str:
    """A number with ``digits`` significant digits; "–" for none, "∞" for unbounded."""
    if value is None:
        return "–"
    if isinstance(value, str):
        return "∞" if value == "inf" else value
    if isinstance(value, float) and math.isinf(value):
        return "∞"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return f"{value:.{digits}g}"


def pct(value, digits: int = 1) -> str:
    """A fraction as a percentage with ``digits`` decimals."""
    if value is None:
        return "–"
    return f"{100 * value:.{digits}f} %"


def relative_percent(value) -> str:
    """A relative difference as a percentage, two significant digits; "∞" for unbounded."""
    if value is None:
        return "–"
    if isinstance(value, str) or math.isinf(value):
        return "∞"
    return f"{100 * value:.2g} %"


def micrometres(mm: float) -> str:
    """``mm`` in µm to 3 digits; round-off below 1 pm shows as 0."""
    return "0 µm" if abs(mm) < 1e-9 else f"{1000 * mm:.3g} µm"


def ppm(value) -> str:
    """Parts per million, as a planner reads them: "none of the samples" when zero."""
    if value is None:
        return "–"
    if value == 0:
        return "none of the samples"
    return f"{value:,.0f} ppm"


def fixed(value, decimals: int = 2) -> str:
    """A fixed number of decimals (one format for a whole column); ∞ and missing as words."""
    if value is None or value == "inf" or (isinstance(value, float) and math.isinf(value)):
        return "–" if value is None else "∞"
    if isinstance(value, float) and math.isnan(value):
        return "–"
    return f"{float(value):,.{decimals}f}"
