"""Interrupts held around code that a Python-level exception would corrupt.

Some C extensions run Python code (imports) in their module initialisation and cannot take a
KeyboardInterrupt raised there: orjson's init imports ``datetime``, ``uuid``, ``dataclasses``
and ``json`` and uses the results unchecked (ijl/orjson#310): a segmentation fault; numba's
``_dispatcher`` prints the interrupt as a traceback and raises its own ImportError. Their
imports are made inside :func:`signals_held`
(docs/decisions/0419-interrupts-held-around-extension-inits.md).
"""
from __future__ import annotations

from contextlib import contextmanager
import signal
import sys
import threading

__all__ = ["signals_held"]

_NAMES = ("SIGINT", "SIGTERM", "SIGHUP")


def _deliver(signum: int, handler, frame) -> None:
    if callable(handler):
        handler(signum, frame)
    elif handler == signal.SIG_DFL:
        signal.signal(signum, signal.SIG_DFL)
        signal.raise_signal(signum)


@contextmanager
def signals_held():
    """Hold SIGINT / SIGTERM / SIGHUP for the duration of the block, then deliver them.

    Inside the block, a signal whose Python handler would run is recorded instead; at the end
    the handlers are put back and every recorded signal is given, once, to its own handler
    (a Ctrl-C in the block is a KeyboardInterrupt at its end; the first exception a handler
    raises is raised once all of them have run). A signal that
    arrives while the handlers are being put back goes straight to its handler. Outside the
    main thread (where handlers cannot be set) and for signals ignored or handled in C, the
    block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    holding = True
    saved: dict[int, object] = {}

    def hold(signum, frame):
        if holding:
            held.append(signum)
        else:  # (between the end of the block and the handler's return)
            _deliver(signum, saved[signum], frame)

    for name in _NAMES:
        signum = getattr(signal, name, None)
        if signum is None:
            continue
        handler = signal.getsignal(signum)
        if handler is None or handler == signal.SIG_IGN:
            continue
        saved[signum] = handler
        signal.signal(signum, hold)
    try:
        yield
    finally:
        holding = False
        for signum, handler in saved.items():
            signal.signal(signum, handler)
        error = None
        for signum in dict.fromkeys(held):  # (every one, even after a handler's exception)
            try:
                _deliver(signum, saved[signum], sys._getframe())
            except BaseException as exc:  # noqa: BLE001 (re-raised below)
                error = error or exc
        if error is not None:
            raise error
