"""Where a run's log is written: in the simulation's process, or in a forked writer process.

Encoding a control step's messages (JSON, MCAP records, chunk compression) costs more than
the physics step of the dual-arm robot. With ``writer="process"`` the simulation hands each
control step to a forked child as one flat float64 record (the MuJoCo state, the command,
the controller's logged state, what the system logs beyond the state), a few microseconds on
the simulation's core; the child re-derives everything a message shows from that record with
its own kinematics pass (the system's ``log_forward``, else ``mj_forward``) and writes the same
messages as the in-process writer (``writer="inline"``): per topic the same times, sequence
numbers and JSON bytes (``tests/test_logproc.py``). Chunk boundaries, and the order of
messages that share a time stamp, may differ between the two writers; each writer is
deterministic (same scenario, same file).

The record, per control step::

    [t_ns, flags, mj_getState(TIME | QPOS | QVEL | ACT | CTRL), command (n_u),
     controller state (flattened, in the controller's log order), system extra]

For a system with ``log_row_template`` / ``log_rows`` (the dual-arm) the child derives a whole
block of records in one kernel and encodes it with :mod:`tsrsim.rowenc`.

Records go to the child in blocks over a pipe (back-pressure: the simulation waits when the
child is behind, so memory stays bounded). The child ignores SIGINT and SIGTERM: the
simulation handles them, sends what it holds and waits for the child to close the file, so
an interrupted run's log is complete up to the last control step. If the simulation dies
(``kill -9``), the child reads the records already sent, then end-of-file, and closes the
log properly: only the records of the last unsent block (at most 64 control steps) are lost.
A failure of the writer reaches the simulation as one :class:`tsrsim.errors.LogWriteError`.

The child is forked (no re-import, no pickling); where ``fork`` is unavailable the writer is
inline.
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from typing import Any

import mujoco
import numpy as np

from tsrsim.errors import LogWriteError

FLAG_FRAMES = 1        # write the frame transforms of this step
FLAG_NO_CONTROLLER = 2  # no controller message (the final state: the controller did not see it)
FLAG_FINAL = 4          # the run's last record: then the system's log_final

_BLOCK_ROWS = 64  # records per pipe message: the writer's lag behind the simulation


def fork_available() -> bool:
    return "fork" in multiprocessing.get_all_start_methods()


def controller_message(controller) -> dict[str, Any] | None:
    """The controller's logged state (its ``log_keys``, or everything), or None if it has none."""
    st = controller.state()
    if not st:
        return None
    keys = getattr(controller, "log_keys", None)
    return {k: st[k] for k in keys} if keys else dict(st)


class DeferredSignals:
    """Within the block, SIGINT / SIGTERM with a Python handler only set a flag; ``deliver()``
    (at a safe point) and the block's normal end call that handler (KeyboardInterrupt,
    mcaplog.Terminated). Python runs signal handlers between any two bytecodes of the main
    thread whichever thread received the signal, so blocking signals would not do. Outside
    the main thread (no handlers can be set there) nothing is deferred."""

    def __init__(self, deliver: bool = True):
        self.pending = None
        self._old = {}
        self._deliver_at_exit = deliver  # False: a signal held is dropped (a final close)

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                handler = signal.getsignal(sig)
                if callable(handler):
                    self._old[sig] = handler
                    signal.signal(sig, self._hold)
        return self

    def _hold(self, signum, frame) -> None:
        if self.pending is None:
            self.pending = signum

    def deliver(self) -> None:
        if self.pending is not None:
            signum, self.pending = self.pending, None
            self._old[signum](signum, None)

    def __exit__(self, exc_type, *exc):
        import signal

        for sig, handler in self._old.items():
            signal.signal(sig, handler)
        if exc_type is None and self._deliver_at_exit:
            self.deliver()
        return False


class _Layout:
    """Flattening of a controller message into floats and back (shapes, dtypes, Python floats)."""

    def __init__(self, message: dict[str, Any] | None):
        self.fields: list[tuple[str, tuple[int, ...], str, int]] = []  # key, shape, kind, size
        if message:
            for k, v in message.items():
                if isinstance(v, (bool, np.bool_)):
                    kind, shape = "bool", ()
                elif isinstance(v, (int, np.integer)) and not isinstance(v, bool):
                    kind, shape = "int", ()
                elif isinstance(v, float):  # includes np.float64
                    kind, shape = "float", ()
                else:
                    a = np.asarray(v)
                    if a.dtype.kind not in "fbiu":
                        raise TypeError(f"controller state {k!r}: a {a.dtype} array cannot be logged "
                                        "by the writer process (numbers only)")
                    kind, shape = f"array:{a.dtype.str}", a.shape
                self.fields.append((k, shape, kind, int(np.prod(shape, dtype=int))))
        self.size = sum(f[3] for f in self.fields)
        # (key, slice of the record, reshape needed): 0-d and 1-D values assign as they are.
        self._plan, i = [], 0
        for k, shape, kind, n in self.fields:
            self._plan.append((k, slice(i, i + n) if shape else i, len(shape) > 1))
            i += n

    def flatten(self, message: dict[str, Any], out: np.ndarray) -> None:
        for k, sl, flat in self._plan:
            v = message[k]
            out[sl] = v.reshape(-1) if flat else v

    def unflatten(self, v: np.ndarray) -> dict[str, Any]:
        msg, i = {}, 0
        for k, shape, kind, n in self.fields:
            if kind == "float":
                msg[k] = float(v[i])
            elif kind == "int":
                msg[k] = int(v[i])
            elif kind == "bool":
                msg[k] = bool(v[i])
            else:
                msg[k] = v[i:i + n].astype(np.dtype(kind[6:])).reshape(shape)
            i += n
        return msg


class InlineLog:
    """The simulation's own process writes every message (the reference behaviour)."""

    def __init__(self, sim, log):
        self.sim, self.log = sim, log

    def step(self, t_ns: int, u: np.ndarray, flags: int) -> None:
        sim = self.sim
        msg = None if flags & FLAG_NO_CONTROLLER else sim._controller_message()
        sim._log_step(self.log, t_ns, u, bool(flags & FLAG_FRAMES), msg)
        if flags & FLAG_FINAL and hasattr(sim.system, "log_final"):
            sim.system.log_final(self.log, t_ns)

    def close(self) -> None:
        self.log.close()


class ProcessLog:
    """Hands the records to a forked writer process (see the module docstring).

    ``log`` is the created :class:`tsrsim.mcaplog.LogWriter` (so a bad path fails here, in
    the simulation's process); after the fork the child owns it, writes its header
    (metadata, attachments, channels; while the simulation already runs) and this process
    only closes its copy of the descriptor.
    """

    def __init__(self, sim, log, block_rows: int = _BLOCK_ROWS):
        m, d = sim.model, sim.data
        self.sim, self.data = sim, d
        self.path = log.path
        first = sim._controller_message()
        self.layout = _Layout(first)
        extra = sim.system.log_extra() if hasattr(sim.system, "log_extra") else np.zeros(0)
        n_u = len(sim.system.actuator_names)
        # The MuJoCo part of a record is mj_getState's (time, qpos, qvel, act, ctrl): one call.
        self.state_spec = int(mujoco.mjtState.mjSTATE_TIME | mujoco.mjtState.mjSTATE_QPOS
                              | mujoco.mjtState.mjSTATE_QVEL | mujoco.mjtState.mjSTATE_ACT
                              | mujoco.mjtState.mjSTATE_CTRL)
        n_state = mujoco.mj_stateSize(m, self.state_spec)
        if n_state != 1 + m.nq + m.nv + m.na + m.nu:
            raise RuntimeError(f"mj_stateSize {n_state}: not (time, qpos, qvel, act, ctrl)")
        sizes = [("t_ns", 1), ("flags", 1), ("time", 1), ("qpos", m.nq), ("qvel", m.nv),
                 ("act", m.na), ("ctrl", m.nu), ("u", n_u), ("controller", self.layout.size),
                 ("extra", np.size(extra))]
        self.slices, i = {}, 0
        for name, n in sizes:
            self.slices[name] = slice(i, i + n)
            i += n
        self.width = i
        sl = self.slices
        self.slices["state"] = slice(sl["time"].start, sl["ctrl"].stop)
        self._fast = (sl["state"], self.state_spec, m, d, sl["u"],
                      sl["controller"] if self.layout.size else None,
                      sl["extra"] if np.size(extra) else None)
        self.block = np.zeros((block_rows, self.width))
        self.rows = 0
        # A controller may write its logged state straight into the record (log_into); it must
        # give what flattening its message gives.
        self._log_into = getattr(sim.controller, "log_into", None)
        if self._log_into is not None and self.layout.size:
            a, b = np.zeros(self.layout.size), np.full(self.layout.size, np.nan)
            self.layout.flatten(first, a)
            self._log_into(b)
            if not np.array_equal(a, b):
                raise RuntimeError(f"{type(sim.controller).__name__}.log_into disagrees with its state()")
        if hasattr(sim.system, "prepare_log_writer"):  # compiled code loaded here is shared by the fork
            sim.system.prepare_log_writer()
        self._error: str | None = None
        ctx = multiprocessing.get_context("fork")
        reader, self._conn = ctx.Pipe(duplex=False)
        status_reader, status_writer = ctx.Pipe(duplex=False)
        # Nothing of the writer is buffered in this process (LogWriter writes with pwrite).
        self._proc = ctx.Process(target=_child_main, name="tsrsim-log-writer", daemon=False,
                                 args=(sim, log, self, reader, self._conn, status_writer, status_reader))
        self._proc.start()
        reader.close()
        status_writer.close()
        self._status = status_reader
        log.detach()  # this process's copy of the file descriptor; the child writes

    # ------------------------------------------------------------ simulation side
    def step(self, t_ns: int, u: np.ndarray, flags: int) -> None:
        ss, spec, m, d, su, sk, se = self._fast
        r = self.block[self.rows]
        r[0] = t_ns
        r[1] = flags
        mujoco.mj_getState(m, d, r[ss], spec)
        r[su] = u
        if sk is not None and not flags & FLAG_NO_CONTROLLER:
            if self._log_into is not None:
                self._log_into(r[sk])
            else:
                self.layout.flatten(self.sim._controller_message(), r[sk])
        if se is not None:
            r[se] = self.sim.system.log_extra()
        self.rows += 1
        if self.rows == len(self.block):
            self._send()

    def _send(self) -> None:
        if not self.rows or self._conn is None:
            self.rows = 0
            return
        # Ctrl-C / SIGTERM during the send are held until it is complete: an interrupt between
        # two partial writes would corrupt the stream, one before it would lose the block.
        with DeferredSignals():
            try:
                self._conn.send_bytes(self.block[:self.rows].tobytes())
                self.rows = 0
            except (BrokenPipeError, OSError):
                self._conn = None
                self.rows = 0
                self._error = self._child_error() or "the log writer process stopped"
        if self._error is not None:
            raise LogWriteError(f"{self.path}: {self._error}")

    def _child_error(self) -> str | None:
        self._proc.join(timeout=5.0)
        try:
            if self._status.poll(0):
                kind, text = self._status.recv()
                return text if kind == "error" else None
        except (EOFError, OSError):
            pass
        return None if self._proc.exitcode == 0 else f"log writer exited with code {self._proc.exitcode}"

    def close(self) -> None:
        """Send what is held, let the child close the file, wait until it has. Idempotent.

        Waits for the child's status message (sent once the file is closed), not for the
        process to exit: its teardown overlaps with what the caller does next (the process is
        reaped by multiprocessing later)."""
        if self._proc is None:
            return
        already_raised = self._error is not None  # by a send: not repeated here
        # A further Ctrl-C while the file is being finished is ignored (the file completes).
        with DeferredSignals(deliver=False):
            try:
                self._send()
            except OSError:
                pass
            if self._conn is not None:
                self._conn.close()  # end-of-file: the child writes the summary and closes
                self._conn = None
            try:
                kind, text = self._status.recv()
            except (EOFError, OSError):  # the child died without a word
                self._proc.join()
                kind, text = "error", f"log writer exited with code {self._proc.exitcode}"
            self._status.close()
            self._proc.join(timeout=0)
            self._proc = None
        if kind != "ok" and not already_raised:
            raise LogWriteError(f"{self.path}: {self._error or text}")


# ------------------------------------------------------------------ child side
def _child_main(sim, log, plan: ProcessLog, reader, writer_end, status, status_reader) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    writer_end.close()  # or end-of-file would never come
    status_reader.close()
    mujoco.set_mjcb_passive(None)  # the child only re-derives kinematics: no force callbacks
    mujoco.set_mjcb_control(None)
    code, message = 0, ("ok", "")
    try:
        sim._write_header(log)
        _child_loop(sim, log, plan, reader)
    except BaseException as exc:  # noqa: BLE001 - reported to the parent as one line
        code, message = 1, ("error", f"log writer failed: {type(exc).__name__}: {exc}")
    try:
        log.close()  # what was written stays readable, also after a failure
    except BaseException as exc:  # noqa: BLE001
        if code == 0:
            code, message = 1, ("error", f"log writer failed to close the file: {type(exc).__name__}: {exc}")
    try:
        status.send(message)  # after the close: the parent may read the file now
    except OSError:
        pass
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _controller_skeleton(layout: _Layout):
    """The controller message as a rowenc skeleton, or None if a field is not a float array."""
    from tsrsim.rowenc import NUM

    skel = {}
    for k, shape, kind, _ in layout.fields:
        if kind == "float":
            skel[k] = NUM
        elif kind == "array:<f8" and len(shape) <= 2:
            skel[k] = [NUM] * shape[0] if len(shape) == 1 else [[NUM] * shape[1] for _ in range(shape[0])]
        else:
            return None
    skel["t"] = NUM
    return skel


class _Blocks:
    """The writer's block path: a system with ``log_row_template`` and ``log_rows`` derives the
    numbers of a whole block of records in one kernel; one RowTemplate encodes them."""

    def __init__(self, sim, system, layout: _Layout):
        from tsrsim.rowenc import RowTemplate

        messages = list(system.log_row_template())
        self.n_system = RowTemplate(messages).n_numbers
        self.with_controller = sim._ch_ctrl is not None and layout.size > 0
        if self.with_controller:
            messages.append((sim._ch_ctrl, _controller_skeleton(layout)))
        self.template = RowTemplate(messages)
        self.frame_bodies = np.asarray(sim._frames.ids, dtype=np.int64)
        self.frame_names = list(sim._frames.names)

    def write(self, sim, log, plan: ProcessLog, rows: np.ndarray) -> None:
        s = plan.slices
        n = rows.shape[0]
        values = np.empty((n, self.template.n_numbers))
        frame_rows = np.flatnonzero(rows[:, 1].astype(np.int64) & FLAG_FRAMES)
        cols = (s["qpos"].start, s["qvel"].start, s["u"].start, s["u"].stop - s["u"].start)
        fpos, fquat = sim.system.log_rows(rows, cols, values, frame_rows, self.frame_bodies)
        t_ns = rows[:, 0].astype(np.int64)
        if self.with_controller:
            values[:, self.n_system:-1] = rows[:, s["controller"]]
            values[:, -1] = rows[:, 0] * 1e-9
        inserts = []
        for k, r in enumerate(frame_rows.tolist()):
            transforms = [("world", name, p, q) for name, p, q in
                          zip(self.frame_names, fpos[k].tolist(), fquat[k].tolist())]
            inserts.append((r, sim._ch_tf, log.frame_transforms_message(int(t_ns[r]), transforms)))
        log.write_rows(self.template, t_ns, values, inserts)


def _child_loop(sim, log, plan: ProcessLog, reader) -> None:
    m, d, system = sim.model, sim.data, sim.system
    s, layout, width = plan.slices, plan.layout, plan.width
    has_extra = s["extra"].stop > s["extra"].start
    final = getattr(system, "log_final", None)
    log_forward = getattr(system, "log_forward", None)
    blocks = None
    if (hasattr(system, "log_rows") and hasattr(system, "log_row_template")
            and (sim._ch_ctrl is None or _controller_skeleton(layout) is not None)):
        blocks = _Blocks(sim, system, layout)
    while True:
        try:
            buf = reader.recv_bytes()
        except EOFError:
            break
        rows = np.frombuffer(buf, dtype=np.float64).reshape(-1, width)
        # The block path takes runs of ordinary rows; the last row (no controller message, then
        # log_final) goes through the per-message path.
        special = (rows[:, 1].astype(np.int64) & (FLAG_NO_CONTROLLER | FLAG_FINAL)) != 0
        i = 0
        while i < len(rows):
            if blocks is not None and not special[i]:
                j = i + 1
                while j < len(rows) and not special[j]:
                    j += 1
                blocks.write(sim, log, plan, rows[i:j])
                i = j
                continue
            r = rows[i]
            i += 1
            t_ns, flags = int(r[0]), int(r[1])
            mujoco.mj_setState(m, d, r[s["state"]], plan.state_spec)
            if log_forward is not None:
                log_forward()  # what the system's log_step reads, cheaper than mj_forward
            else:
                mujoco.mj_forward(m, d)
            if has_extra:
                system.set_log_extra(r[s["extra"]])
            msg = None
            if layout.size and not flags & FLAG_NO_CONTROLLER:
                msg = layout.unflatten(r[s["controller"]])
            sim._log_step(log, t_ns, r[s["u"]].copy(), bool(flags & FLAG_FRAMES), msg)
            if flags & FLAG_FINAL and final is not None:
                final(log, t_ns)
