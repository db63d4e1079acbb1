"""Numbers read from text files: one rule for every CSV the tool reads.

A cell is a plain decimal number, optionally signed and with an exponent: ``3``,
``-0.5``, ``1e-3``. Python's ``float()`` takes more than a planner means (``3_0`` is 30,
``nan``, ``inf``, digits of other scripts), and a cell misread silently is worse than
one refused.
"""

from __future__ import annotations

import re

DECIMAL = re.compile(r"^[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?$")

# Text files may begin with a UTF-8 byte-order mark (spreadsheet programs write one).
ENCODING = "utf-8-sig"


def decimal(text: str) -> float | None:
    """The number in ``text`` (surrounding spaces allowed), or None where it is not a plain decimal."""
    text = text.strip()
    return float(text) if DECIMAL.match(text) else None
