"""Functions that close a log: a signal met while one of them runs is held, not raised.

A writer's signal handler (tsrsim.io.log) holds SIGINT / SIGTERM / SIGHUP while it writes a
block; between blocks it raises them. A function marked :func:`closing` extends the hold to
itself, from its first instruction (a flag it set could only protect what follows the
store, and Python handles a pending signal at a function's entry): the run's end record,
its footer and the rename are written whatever instruction the interrupt meets. Kept apart
from tsrsim.io.log so that the loop can mark its functions without importing the writer.
"""
from __future__ import annotations

__all__ = ["closing", "in_closing"]

_CLOSING_CODES: set = set()


def closing(func):
    """Mark ``func`` as part of a log's close: a SIGINT / SIGTERM / SIGHUP that an open
    writer's handler meets while ``func`` is on the stack (its first instruction included,
    where no flag it could set protects it yet) is held like one inside a writer block, so
    that an interrupt cannot stop a run between its end and its log's footer
    (docs/decisions/0417-interrupts-while-a-log-is-closed.md)."""
    _CLOSING_CODES.add(func.__code__)
    return func


def in_closing(frame) -> bool:
    while frame is not None:
        if frame.f_code in _CLOSING_CODES:
            return True
        frame = frame.f_back
    return False
