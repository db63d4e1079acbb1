"""The one base class of every error a user's input can cause (exit code 2, one line)."""


class InputError(ValueError):
    """Bad input: a study file, a case table, a CLI option, an impossible drive, or a run refused."""
