"""Errors tsrsim reports to its users.

Every error a user can cause (a bad scenario, an unknown controller, a corrupt log)
is a :class:`TsrsimError` whose message is one line naming the file, the key and what
was expected. The CLI prints that line and exits with ``exit_code``, no traceback.
"""
from __future__ import annotations


class TsrsimError(Exception):
    """Base class. The CLI prints ``str(e)`` and exits with ``exit_code``."""

    exit_code = 2


class ScenarioError(TsrsimError):
    """A scenario file or override is malformed or out of range."""

    exit_code = 2

    def __init__(self, source: str, key: str, expected: str):
        self.source, self.key, self.expected = source, key, expected
        key = key if len(key) <= 120 else key[:117] + "..."  # (a hostile key: a short excerpt)
        where = f"{source}: " if source else ""
        keypart = f"key '{key}': " if key else ""
        super().__init__(f"{where}{keypart}{expected}")


class LogError(TsrsimError):
    """A log file is missing, unreadable, corrupt or not a tsrsim log."""

    exit_code = 2


class LogFieldError(LogError, KeyError):
    """A message of a log that its schema (or the reader of the field) does not accept: one
    line naming the channel, the message's time, the field, what was expected and what is
    there. A KeyError too (a field that is not there)."""

    def __str__(self) -> str:  # (KeyError's own str quotes the message)
        return str(self.args[0]) if self.args else ""


class LogWriteError(TsrsimError, OSError):
    """Writing a run's log failed (a disk error in the writer thread). What was
    written before stays readable."""

    exit_code = 1


class SimulationError(TsrsimError):
    """The simulation failed (diverged, MuJoCo warning) at the control step starting at ``t``
    (the run's ``t_end``). The log is finalised; it ends at ``t``.

    ``quantity``: what went wrong (``"command u.tau_a1"``, ``"state q.joint_a1"``,
    ``"MuJoCo warning mjWARN_BADQACC"``); ``detail``: its value and why it stopped the run."""

    exit_code = 1

    def __init__(self, t: float, quantity: str, detail: str):
        self.t, self.quantity, self.detail = t, quantity, detail
        # 9 significant digits: the control step's time as the command line prints it
        # (t_end, 3 decimals), without 6-digit rounding past 1000 s.
        super().__init__(f"simulation failed at t = {t:.9g} s: {quantity} {detail}")


class LogAbandoned(LogWriteError, ValueError):
    """A write to a log abandoned after its disk stalled (a signal arrived, the writer gave up,
    and the signal's handler did not end the run). A ValueError too: what a write to a closed
    writer raises."""

    exit_code = 1


class ControllerError(SimulationError):
    """A controller failed at the control step starting at ``t``: it raised, returned a
    command that is not a float array of the actuators' shape, or took longer than the run's
    wall-time limit. The run's status is ``"failed"``; the log is finalised, ending at ``t``."""

    exit_code = 1

    def __init__(self, t: float, controller: str, problem: str):
        self.controller, self.problem = controller, problem
        super().__init__(t, f"controller {controller!r}", problem)
        Exception.__init__(self, f"controller {controller!r} failed at t = {t:.9g} s: {problem}")


class OutputError(TsrsimError):
    """An output path cannot be written safely: a directory, a device, a symbolic link, outside
    the output folder, an input of the run, held by another run, or refused by the OS."""

    exit_code = 2


def caused_by_interrupt(exc: BaseException) -> bool:
    """Whether a KeyboardInterrupt is somewhere in ``exc``'s chain of causes (Ctrl-C inside a C
    extension's initialisation: an ImportError caused by it, possibly wrapped in the importing
    package's own ImportError)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
