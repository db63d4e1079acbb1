"""The one base class of every error a user's input can cause (exit code 2, one line)."""


class InputError(ValueError):
    """Bad input: a study file, a case table, a CLI option, an impossible drive, or a run refused."""


class AuditStopped(RuntimeError):
    """The fast path disagrees with the exact solver systematically (:mod:`montecarlo.mc.audit`);
    the message says what to do. The run's finished work stays on disk. Exit code 3."""


class StudyError(InputError):
    """A bad study file; the message is one line naming file and key."""


class AnalysisError(InputError):
    """A question this drive cannot answer (say, a limit the profile error alone breaks)."""


class RunRefused(InputError):
    """The run folder is locked by another run, or holds a complete run (without force)."""
