"""The drive's model (docs/model.md §1–6): geometry, ISO 286 tolerance zones, the exact contact
and the exact kinematic solver. Everything else is checked against this package.
"""
