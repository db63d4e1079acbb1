"""The drive's keys: one table for case tables (CSV columns) and study files (``[drive]``).

A drive is given by ``z1`` and either the module form ``module_mm, addendum_factor,
pin_factor`` or the direct form ``pin_circle_radius_mm, eccentricity_mm,
pin_radius_mm``; optionally an output mechanism, all four of ``output_pins,
output_pin_diameter_mm, bolt_circle_diameter_mm, bore_diameter_mm`` (docs/model.md §2).
:func:`read_drive` builds the :class:`~montecarlo.model.geometry.Drive` from any reader
that can say whether a key is given, read it as a number or a whole number, and make its
own one-line error naming the file and the key.
"""

from __future__ import annotations

from typing import Protocol

from ..model.geometry import Drive, GeometryError, OutputMechanism
from ..model.loaded import LAWS, Load, LoadError

MODULE_FORM = ("module_mm", "addendum_factor", "pin_factor")
DIRECT_FORM = ("pin_circle_radius_mm", "eccentricity_mm", "pin_radius_mm")
MECHANISM = ("output_pins", "output_pin_diameter_mm", "bolt_circle_diameter_mm", "bore_diameter_mm")
DRIVE_KEYS = ("z1", *MODULE_FORM, *DIRECT_FORM, *MECHANISM)

FIELD_KEY = {
    "z1": "z1",
    "module_mm": "module_mm",
    "addendum_factor": "addendum_factor",
    "pin_factor": "pin_factor",
    "pin_circle_radius": "pin_circle_radius_mm",
    "eccentricity": "eccentricity_mm",
    "pin_radius": "pin_radius_mm",
    "output_pins": "output_pins",
    "output_pin_diameter": "output_pin_diameter_mm",
    "bolt_circle_diameter": "bolt_circle_diameter_mm",
    "bore_diameter": "bore_diameter_mm",
}
"""The key that sets each field of :class:`Drive` and :class:`OutputMechanism`."""

MODULE_KEY = {"pin_circle_radius": "module_mm", "eccentricity": "addendum_factor", "pin_radius": "pin_factor"}
"""In the module form, the key each derived length comes from."""

LOAD_KEYS = (
    "rated_torque_nm", "face_width_mm", "test_torque_nm", "contact_law", "contact_stiffness_n_per_mm",
    "youngs_modulus_mpa", "poisson_ratio",
)  # fmt: skip
"""The loaded drive's keys (docs/model.md §8): the load columns of a case table (``montecarlo evaluate``)."""


class DriveSource(Protocol):
    """What :func:`read_drive` needs of a reader (a CSV row, a TOML table)."""

    def has(self, key: str) -> bool: ...

    def number(self, key: str, positive: bool = True) -> float: ...

    def whole(self, key: str) -> int: ...

    def word(self, key: str) -> str: ...

    def fail(self, key: str, message: str) -> Exception: ...


def read_drive(source: DriveSource) -> Drive:
    """The drive the keys of ``source`` describe; a bad or missing key raises the
    reader's error naming it (a geometry the model cannot take names the key that set it)."""
    z1 = source.whole("z1")
    module_given = [k for k in MODULE_FORM if source.has(k)]
    direct_given = [k for k in DIRECT_FORM if source.has(k)]
    if module_given and direct_given:
        raise source.fail(
            direct_given[0],
            f"give either the module form ({', '.join(MODULE_FORM)}) or the direct form ({', '.join(DIRECT_FORM)}), "
            "not both",
        )
    form = DIRECT_FORM if direct_given else MODULE_FORM
    for key in form:
        if not source.has(key):
            raise source.fail(key, "missing")
    values = {key: source.number(key, positive=key != "addendum_factor") for key in form}
    output = None
    try:
        if any(source.has(k) for k in MECHANISM):
            for key in MECHANISM:
                if not source.has(key):
                    raise source.fail(key, f"missing (the output mechanism needs all four: {', '.join(MECHANISM)})")
            output = OutputMechanism(
                source.whole("output_pins"),
                source.number("output_pin_diameter_mm"),
                source.number("bolt_circle_diameter_mm"),
                source.number("bore_diameter_mm"),
            )
        if form == MODULE_FORM:
            return Drive.from_module(z1, values["module_mm"], values["addendum_factor"], values["pin_factor"], output)
        return Drive(z1, values["pin_circle_radius_mm"], values["eccentricity_mm"], values["pin_radius_mm"], output)
    except GeometryError as error:
        key = FIELD_KEY.get(error.field, error.field)
        if form == MODULE_FORM:  # R, e and rp were derived from these keys
            key = MODULE_KEY.get(error.field, key)
        raise source.fail(key, error.message) from None


def read_load(source: DriveSource) -> Load | None:
    """The load the keys of ``source`` describe (:data:`LOAD_KEYS`), or None where none is
    given; a bad or missing key raises the reader's error naming it."""
    if not any(source.has(k) for k in LOAD_KEYS):
        return None
    for key in ("rated_torque_nm", "face_width_mm"):
        if not source.has(key):
            raise source.fail(key, "missing (a loaded drive needs rated_torque_nm and face_width_mm)")
    law = source.word("contact_law") if source.has("contact_law") else "hertz"
    if law not in LAWS:
        raise source.fail("contact_law", f"must be one of {', '.join(LAWS)}, got {law!r}")
    numbers = {
        key: source.number(key, positive=key != "poisson_ratio")
        for key in LOAD_KEYS
        if key != "contact_law" and source.has(key)
    }
    try:
        return Load(contact_law=law, **numbers)
    except LoadError as error:
        raise source.fail(error.field, error.message) from None
