"""A watchdog that interrupts a controller step that does not return (docs/decisions/0305-controller-watchdog.md).

::

    with Watchdog(limit_s) as watch:
        slot = watch.slot
        ...
        slot[0] = time.perf_counter()      # the step starts
        try:
            cmd = controller.step(t, meas)
        except StepTimeout:
            ...                            # "did not return within limit_s s"
        slot[0] = 0.0                      # the step returned

The loop's per-step cost is two stores into a list: no thread wakes up per step. A daemon
thread polls the slot every ``poll_s`` (0.1-0.5 s); when one step has run longer than the
limit it interrupts the thread that runs it:

* the main thread: a real signal (``SIGALRM``, sent to that thread with
  ``signal.pthread_kill``) whose handler, installed for the run, raises :class:`StepTimeout`
  if the step is still running. A signal also wakes a blocking call (``time.sleep``, a
  ``select``), which Python then resumes only if the handler does not raise.
* another thread (signal handlers are the main thread's): ``PyThreadState_SetAsyncExc``,
  which the interpreter raises at that thread's next bytecode. A blocking call in that thread
  is not woken; it raises when it returns.

Limits: compiled code (a C extension, a numba function) that holds the GIL and does not
return cannot be interrupted by either means; the step's wall time is still checked when it
returns. The main thread's ``SIGALRM`` handler is replaced for the run's duration (and put
back after); a process whose own code uses ``SIGALRM`` should run the loop in another thread.
"""
from __future__ import annotations

import ctypes
import math
import os
import signal
import threading
import time

#: Environment variable: the wall-time limit (s) of one controller step for ``tsrsim run``
#: (default :data:`tsrsim.core.loop.CONTROLLER_TIMEOUT_S`).
ENV_TIMEOUT = "TSRSIM_CONTROLLER_TIMEOUT_S"

_SIGNAL = getattr(signal, "SIGALRM", None)


class StepTimeout(BaseException):
    """Raised inside a controller step that ran past the limit. A BaseException, as
    KeyboardInterrupt is, so that a law's own ``except Exception`` does not swallow it."""


def poll_interval(limit_s: float) -> float:
    """How often the watchdog looks at the slot: a quarter of the limit, within 0.1-0.5 s."""
    return min(0.5, max(0.1, limit_s / 4.0))


class Watchdog:
    """Interrupts the thread that entered it when ``slot[0]`` (a step's start,
    ``time.perf_counter()``; 0.0: no step running) is older than ``limit_s``. A limit of
    None or infinity: no thread, nothing installed (the slot is still there to write)."""

    def __init__(self, limit_s: float | None):
        self.limit = math.inf if limit_s is None else float(limit_s)
        self.slot = [0.0]
        self.fired = False
        self._stop = threading.Event()
        self._thread = None
        self._target = None
        self._main = False
        self._previous = None

    # ------------------------------------------------------------------ the loop's side
    def __enter__(self) -> "Watchdog":
        if not math.isfinite(self.limit):
            return self
        self._target = threading.get_ident()
        self._main = threading.current_thread() is threading.main_thread() and _SIGNAL is not None
        if self._main:
            self._previous = signal.signal(_SIGNAL, self._on_signal)
        self._thread = threading.Thread(target=self._watch, name="tsrsim-controller-watchdog", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.slot[0] = 0.0
        if self._thread is None:
            return
        self._stop.set()
        self._thread.join()
        if self._main:
            signal.signal(_SIGNAL, signal.SIG_DFL if self._previous is None else self._previous)

    def _on_signal(self, signum, frame) -> None:
        # Runs in the main thread between two of its bytecodes: no race with the loop's store
        # of 0.0 after the step (a late signal finds the slot cleared and does nothing).
        if self.fired and self.slot[0]:
            self.slot[0] = 0.0  # (once a step: the loop's report of it is not interrupted)
            raise StepTimeout

    # ---------------------------------------------------------------- the watcher's side
    def _watch(self) -> None:
        poll, slot, clock = poll_interval(self.limit), self.slot, time.perf_counter
        while not self._stop.wait(poll):
            start = slot[0]
            if not start or clock() - start <= self.limit:
                continue
            self.fired = True
            if self._main:
                signal.pthread_kill(self._target, _SIGNAL)
            else:
                ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(self._target), ctypes.py_object(StepTimeout))
            # One interrupt per overrun: wait for this step to end before looking again.
            while slot[0] == start and not self._stop.wait(poll):
                pass
            self.fired = False


def limit_from_env(default: float | None) -> float | None:
    """The step limit from :data:`ENV_TIMEOUT` if set (a positive number of seconds), else
    ``default``. A bad value raises ValueError naming the variable."""
    text = os.environ.get(ENV_TIMEOUT)
    if text is None or not text.strip():
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0:
        raise ValueError(f"environment variable {ENV_TIMEOUT}={text[:40]!r}: expected a positive number of seconds")
    return value
