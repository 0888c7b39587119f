"""The simulation loop: scenario -> model -> (physics steps, control period) -> logs.

::

    sc = load_scenario("detumble")
    result = Simulation(sc).run("runs/detumble.mcap")

Each control period: measure -> controller.step -> command check -> actuators (saturated)
-> log -> ``substeps`` physics steps (orbital forces evaluated inside MuJoCo's passive
callback at every integrator stage) -> forward pass at the new state -> warning check.

Divergence (docs/decisions/0105-divergence-detection.md) stops the run at the control step
where it appears, with that step's time on the error and on the result (``t_end``), and the
log ending there: a command that is not finite or beyond :data:`ABSURD` (checked before it is
applied; the torque limits clip the finite ones), an initial state likewise, and any MuJoCo
warning raised by the step's physics (MuJoCo's own checks of qpos, qvel, qacc and ctrl).

The loop calls the system only through its declared interface
(:class:`tsrsim.core.system.System`). Its clock is an integer number of nanoseconds: step k
starts at ``k * dt_ns`` ns, ``t = k * dt_ns / 1e9`` s (the nearest double; no accumulated
rounding), so the log's time stamps are exact.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import platform
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

import numba

import controllers
from tsrsim import __version__
from tsrsim.errors import ControllerError, LogError, ScenarioError, SimulationError
from tsrsim.core.external_forces import ExternalForces, OrbitalForces, OrbitSettings
from tsrsim.scenario import Scenario
from tsrsim.io.schemas import CONTROLLER_STATE_SCHEMA
from tsrsim.systems import make_system
from tsrsim.io.scene import BodyFrames

_WARNING_NAMES = {int(v): k for k, v in mujoco.mjtWarning.__members__.items() if k != "mjNWARNING"}

#: A command or state component beyond this magnitude (SI units: N, N m, m, rad, m/s, rad/s)
#: or not finite stops the run: MuJoCo's own bound (``mjMAXVAL``), beyond which it zeroes the
#: controls (mjWARN_BADCTRL) or resets the data (mjWARN_BADQPOS / BADQVEL / BADQACC).
ABSURD = float(mujoco.mjMAXVAL)

#: Wall time (s) one ``controller.step`` may take before the run stops with a ControllerError
#: (checked when it returns; generous: a compiled law's first call compiles it).
CONTROLLER_TIMEOUT_S = 60.0


@numba.njit(cache=True)
def _within(u, bound):
    """Every element of ``u`` finite and at most ``bound`` in magnitude (a NaN fails)."""
    for x in u.flat:
        if not abs(x) <= bound:
            return False
    return True


# MuJoCo's warning callback is process-global: one router, installed while runs are under
# way, hands each warning to the run of the thread that raised it (several runs may share
# the process, in threads; docs/decisions/0221-per-data-passive-dispatch.md).
_warning_sinks = threading.local()
_warning_lock = threading.Lock()
_warning_runs = [0, None]  # runs under way, the handler installed before the first


def _route(msg) -> None:
    sink = getattr(_warning_sinks, "sink", None)
    if sink is not None:
        sink.append(str(msg).strip())
    elif _warning_runs[1] is not None:
        _warning_runs[1](msg)
    else:
        print(f"WARNING: {msg}", file=sys.stderr)


def _warning_route(sink: list | None) -> None:
    """Collect this thread's MuJoCo warnings into ``sink`` (a run starts), or stop (None)."""
    with _warning_lock:
        if sink is not None:
            if _warning_runs[0] == 0:
                _warning_runs[1] = mujoco.get_mju_user_warning()
                mujoco.set_mju_user_warning(_route)
            _warning_runs[0] += 1
        else:
            _warning_runs[0] -= 1
            if _warning_runs[0] == 0:
                mujoco.set_mju_user_warning(_warning_runs[1])
                _warning_runs[1] = None
        _warning_sinks.sink = sink


def _in_step(t: float, period: float) -> str:
    return f"in the control step from t = {t:.9g} s to {t + period:.9g} s"


def _why(value: float) -> str:
    return "is not finite" if not math.isfinite(value) else f"is beyond {ABSURD:g} (mujoco.mjMAXVAL)"


def versions() -> dict[str, str]:
    """Versions of everything that decides a run's numbers."""
    return {
        "tsrsim": __version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


_FLAG_FRAMES, _FLAG_NO_CONTROLLER, _FLAG_FINAL = 1, 2, 4  # of _StepLog.step


class _StepLog:
    """A control step's messages, written in this process (tsrsim.io.log)."""

    def __init__(self, sim, log):
        self.sim, self.log = sim, log

    def step(self, t_ns: int, u: np.ndarray, flags: int) -> None:
        """``flags``: _FLAG_FRAMES (frame transforms too), _FLAG_NO_CONTROLLER (no controller
        message: it did not see this state), _FLAG_FINAL (the last step: the system's log_final)."""
        sim = self.sim
        if flags & _FLAG_NO_CONTROLLER:
            msg = None
        else:  # (the row path needs no dict)
            msg = True if sim._ctrl_row is not None else sim._controller_message()
        sim._log_step(self.log, t_ns, u, bool(flags & _FLAG_FRAMES), msg)
        if flags & _FLAG_FINAL and hasattr(sim.system, "log_final"):
            sim.system.log_final(self.log, t_ns)

    def close(self) -> None:
        self.log.close()


@dataclass
class RunResult:
    """Outcome of one run."""

    scenario: Scenario
    controller: str
    status: str  # "completed", "diverged", "failed" (the controller: ControllerError) or "interrupted"
    t_end: float
    n_control_steps: int
    wall_time_s: float
    log_path: Path | None = None
    error: SimulationError | None = None
    states: np.ndarray | None = None  # (steps + 1, n) when recorded
    _summary: dict | None = field(default=None, repr=False, compare=False)

    @property
    def summary(self) -> dict | None:
        """The run's metrics: the dict ``tsrsim summary --json`` prints for its log, computed
        during the run from the records as they were logged; None for a run without a log."""
        return self._summary

    @property
    def realtime_factor(self) -> float:
        return self.t_end / self.wall_time_s if self.wall_time_s > 0 else float("inf")


class Simulation:
    """One scenario, ready to run.

    Args:
      scenario: the validated scenario.
      model: an already compiled model to use instead of building one (replay).
      model_xml: its XML, if known (embedded in the log).
    """

    def __init__(self, scenario: Scenario, *, model: mujoco.MjModel | None = None, model_xml: str | None = None):
        self.scenario = scenario
        self.system = make_system(scenario, model=model)
        if model_xml is not None:
            self.system.model_xml = model_xml
        self.model, self.data = self.system.model, self.system.data
        orbit = scenario.orbit
        self.orbital = None
        if orbit.enabled:
            disabled = tuple(orbit.disabled_bodies) + tuple(self.system.orbit_disabled_bodies)
            try:
                self.orbital = OrbitalForces(
                    self.model, self.data,
                    OrbitSettings(orbit.model, orbit.rate_rad_s, orbit.gravity_gradient_torque),
                    disabled,
                )
            except ValueError as exc:
                raise ScenarioError(scenario.name, "orbit.disabled_bodies", str(exc)) from None
        self.external = ExternalForces(self.model, self.data, self.orbital)
        self.system.reset()
        # Sensor and actuator models (tsrsim.core.sensors; off: the system's own measure/apply).
        self.errors = None
        if scenario.sensors or scenario.actuators != type(scenario.actuators)():
            from tsrsim.core.sensors import ErrorModels

            self.errors = ErrorModels(scenario, self.system.measure(0.0), len(self.system.actuator_names))
        try:
            self.controller = controllers.make(scenario.controller.name, self._context())
        except controllers.UnknownControllerError as exc:
            raise ScenarioError(scenario.name, "controller.name", exc.args[0]) from None
        except (ValueError, TypeError) as exc:
            raise ScenarioError(scenario.name, "controller.params", str(exc)) from None

    def _context(self) -> controllers.ControllerContext:
        sc = self.scenario
        return controllers.ControllerContext(
            system=sc.system,
            coord_names=tuple(self.system.coord_names),
            actuator_names=tuple(self.system.actuator_names),
            control_dt=sc.control.period_s,
            params=dict(sc.controller.params),
            initial=self.system.measure(0.0) if self.errors is None else self.errors.first(self.system.measure(0.0)),
            extra=self.system.controller_extra(),
        )

    # -------------------------------------------------------------- logging
    def _open_log(self, path: Path):
        """Create the log file (a bad path fails here) and write its header; the summary
        metrics follow its chunks as they are written (tsrsim.analysis.summary)."""
        from tsrsim.analysis.summary import make_metrics

        log = self._create_log(path)
        try:
            self._write_header(log)
        except BaseException:  # (an interrupt during the header: the file is still finished)
            log.close()
            raise
        self._metrics = make_metrics(log.metadata)
        log.tap(self._metrics.update, self._metrics.wants())
        return log

    def _close_log(self, log, status: str) -> dict | None:
        """The run's end (its status) in the log, the log closed; the summary."""
        from tsrsim.analysis.summary import RUN_END_METADATA, assemble

        writer = log.log
        try:
            with contextlib.suppress(ValueError):  # (closed: abandoned after a stall)
                writer.add_metadata(RUN_END_METADATA, {"status": status})
        finally:
            writer.close()
        try:
            return assemble(writer.metadata, self._metrics, truncated=writer.abandoned, status=status)
        except LogError:  # nothing logged to summarise (a bad initial state): as `tsrsim summary`
            return None

    def _create_log(self, path: Path):
        from tsrsim.io.log import LogWriter

        return LogWriter(path, chunk_size=self.scenario.log.chunk_size_bytes)

    def _write_header(self, log) -> None:
        """Metadata, attachments (scenario, model XML and binary), channels, the scene."""
        from tsrsim.io import log as mcaplog

        sc = self.scenario
        vers = versions()
        log.add_metadata("tsrsim", {
            **{f"version.{k}": v for k, v in vers.items()},
            "scenario": sc.name, "system": sc.system, "controller": sc.controller.name,
            "seed": str(sc.seed), "physics_dt_s": repr(sc.physics.timestep_s),
            "control_dt_s": repr(sc.control.period_s), "duration_s": repr(sc.duration_s),
        })
        gains = getattr(self.controller, "gains", None)
        if gains is not None and dataclasses.is_dataclass(gains):
            log.add_metadata("controller_gains", {
                f.name: json.dumps(np.asarray(getattr(gains, f.name)).tolist())
                for f in dataclasses.fields(gains)
            })
        log.add_attachment("scenario.yaml", sc.to_yaml().encode(), "application/yaml")
        if self.system.model_xml is not None:
            log.add_attachment("model.xml", self.system.model_xml.encode(), "application/xml")
        buf = np.zeros(mujoco.mj_sizeModel(self.model), dtype=np.uint8)
        mujoco.mj_saveModel(self.model, None, buf)
        log.add_attachment("model.mjb", buf.tobytes(), "application/octet-stream")
        self.system.log_channels(log)
        self._frames = BodyFrames(self.model, self.data)
        self._ch_tf = log.channel("/tf", "foxglove.FrameTransforms", mcaplog.FRAME_TRANSFORMS_SCHEMA)
        self._ch_scene = log.channel("/scene", "foxglove.SceneUpdate", mcaplog.SCENE_UPDATE_SCHEMA)
        self._ch_ctrl = self._ctrl_row = None
        first = self._controller_message()
        if first:  # protobuf with the first message's fields where they are numbers (tsrsim.io.log)
            self._ch_ctrl = log.channel("/controller/state", "tsrsim.ControllerState", CONTROLLER_STATE_SCHEMA,
                                        fields={**first, "t": 0.0})
            self._ctrl_row = log.controller_row(self._ch_ctrl, self.controller, first)
        log.write(self._ch_scene, 0, self._frames.scene_update({"sec": mcaplog.RUN_EPOCH_NS // 10**9, "nsec": 0}))

    def _controller_message(self):
        """The controller's logged state (its ``log_keys``, or everything), or None if it has none."""
        st = self.controller.state()
        if not st:
            return None
        keys = getattr(self.controller, "log_keys", None)
        return {k: st[k] for k in keys} if keys else dict(st)

    def _log_step(self, log, t_ns: int, u: np.ndarray, frames: bool, controller_msg: dict | None) -> None:
        """Write one control step's messages."""
        self.system.log_step(log, t_ns, u)
        if self._ctrl_row is not None and controller_msg is not None:
            self._ctrl_row(t_ns)  # the controller's log_into: its state without the dict
        elif self._ch_ctrl is not None and controller_msg is not None:
            controller_msg["t"] = t_ns * 1e-9
            log.write(self._ch_ctrl, t_ns, controller_msg)
        if frames:
            log.write_frame_transforms(self._ch_tf, t_ns, self._frames.transforms())

    # ------------------------------------------------------------------ run
    # Divergence checks (docs/decisions/0105). Each returns the SimulationError to raise, or
    # None. MuJoCo checks qpos, qvel, qacc and ctrl for NaN, Inf and |x| > mjMAXVAL at every
    # step; on a bad one it warns (counts in data.warning) and zeroes the controls or resets
    # the data (time -> 0) instead of raising, so the loop stops on the warning.
    def _bad_state(self, t: float) -> SimulationError | None:
        """The system's state (``state_vector``, at time ``t``) not finite or beyond ABSURD:
        its first such component."""
        x = self.system.state_vector()
        bad = np.flatnonzero(~(np.abs(x) <= ABSURD))
        if not bad.size:
            return None
        i = int(bad[0])
        names = self._state_names()
        name = names[i] if i < len(names) else f"x{i}"
        return SimulationError(t, f"state {name}", f"= {x[i]:.3g} {_why(float(x[i]))}")

    def _controller_error(self, t: float, problem: str) -> ControllerError:
        return ControllerError(t, self.scenario.controller.name, problem)

    def _command_error(self, t: float, command) -> SimulationError | None:
        """The controller's command at ``t`` not a float array of the actuators' shape (a
        ControllerError), or not finite or beyond ABSURD (before the torque limits): its first
        such component, or the state's if that is bad too (the cause)."""
        n = len(self.system.actuator_names)
        try:
            u = np.asarray(command)
            if u.dtype.kind not in "biuf":  # (None, strings, objects: not numbers)
                raise TypeError
            u = u.astype(float)
        except (TypeError, ValueError):
            return self._controller_error(t, f"returned {type(command).__name__} {command!r:.60}, expected a "
                                             f"float array of shape ({n},) ({', '.join(self.system.actuator_names)})")
        if u.shape != (n,):
            return self._controller_error(t, f"returned a command of shape {u.shape}, expected ({n},) "
                                             f"({', '.join(self.system.actuator_names)})")
        bad = np.flatnonzero(~(np.abs(u) <= ABSURD))
        if not bad.size:
            return None
        state = self._bad_state(t)
        if state is not None:
            return state
        i = int(bad[0])
        names = self.system.actuator_names
        name = names[i] if i < len(names) else str(i)
        units = self.system.actuator_units
        unit = units[i] if i < len(units) else None
        value = f"{u[i]:.3g}" + (f" {unit}" if unit else "")
        return SimulationError(t, f"command u.{name}",
                               f"= {value} {_why(float(u[i]))} (controller {self.scenario.controller.name!r})")

    def _warning_error(self, t: float, where: str) -> SimulationError | None:
        """A MuJoCo warning counted in ``data.warning`` (``where``: when it was raised, for
        the message), reported at ``t``. The text is MuJoCo's own message for it (with
        MuJoCo's time), the first one collected if several."""
        counts = np.asarray(self.data.warning.number)
        hit = [i for i in range(counts.size) if counts[i] > 0]
        if not hit:
            return None
        info = np.asarray(self.data.warning.lastinfo)
        texts = {i: mujoco.mju_warningText(i, int(info[i])) for i in hit}
        chosen, message = hit[0], texts[hit[0]]
        for msg in self._warning_messages:  # in the order they came: the first one that is counted
            found = [i for i in hit if msg.startswith(texts[i].split(" at ")[0].rstrip("."))]
            if found:
                chosen, message = found[0], msg
                break
        return SimulationError(t, f"MuJoCo warning {_WARNING_NAMES.get(chosen, str(chosen))}",
                               f"{where}: {message}")

    def _on_warning(self, t: float, period: float) -> None:
        """MuJoCo reported a warning (the callback: ``self._warnings`` not empty) during the
        step from ``t``: raise its SimulationError if it was counted; a message that no
        counter backs (not one of MuJoCo's simulation warnings) is kept, and the run goes on."""
        self._warning_messages.extend(self._warnings)
        self._warnings.clear()
        err = self._warning_error(t, _in_step(t, period))
        if err is not None:
            raise err

    def _state_names(self):
        return self.system.state_names

    def run(self, log_path: str | Path | None = None, duration: float | None = None, *,
            progress=None, record_states: bool = False,
            controller_timeout_s: float | None = CONTROLLER_TIMEOUT_S) -> RunResult:
        """Run from the initial state; log to ``log_path`` (MCAP) if given.

        Args:
          log_path: MCAP file to write (parent directories are created), or None.
          duration: simulated time, s (default: the scenario's).
          progress: ``progress(t, duration)`` called about 100 times, or None.
          record_states: keep ``system.state_vector()`` of every control step in the result.
          controller_timeout_s: wall time one ``controller.step`` may take (None: no limit).

        Raises nothing for divergence, a controller's fault or interruption: the result's
        ``status`` says, and the log is finalised up to that point. (The CLI turns them into exit codes.)
        """
        from tsrsim.io import log as mcaplog

        sc = self.scenario
        duration = sc.duration_s if duration is None else float(duration)
        n_steps = int(np.floor(duration / sc.control.period_s + 1e-9))
        dt_ns = int(round(sc.control.period_s * 1e9))  # the clock: step k starts at k * dt_ns ns
        period = dt_ns / 1e9
        substeps = sc.substeps
        m, d = self.model, self.data
        system, controller = self.system, self.controller
        system.reset()
        controller.reset()
        log = None
        status, error = "completed", None
        frame_every = max(1, int(round(1.0 / (sc.log.frame_rate_hz * sc.control.period_s))))
        progress_every = max(1, n_steps // 100)
        states = [] if record_states else None
        t0_wall = time.perf_counter()
        k = 0
        u = np.zeros(len(system.actuator_names))
        # The one optional controller hook: told the saturated command, which is what acted.
        record_applied = getattr(controller, "record_applied", None)
        # MuJoCo prints its warnings to stderr; collect them for one clear message instead.
        # mj_warning calls this for a warning whose counter is 0 (its first): with the counters
        # zero at the start (checked), every warning of the run comes through it, so a
        # non-empty list is the loop's per-step test.
        self._warnings = []
        self._warning_messages = []
        _warning_route(self._warnings)
        try:
            # Signal handlers can only be set from the main thread: a run in another thread
            # leaves SIGTERM to the main thread's handler.
            main = threading.current_thread() is threading.main_thread()
            with mcaplog.install_sigterm_handler() if main else contextlib.nullcontext(), \
                    system.external_context(self.external):
                mujoco.mj_forward(m, d)
                if log_path is not None:
                    log_path = Path(log_path)
                    log_path.parent.mkdir(parents=True, exist_ok=True)
                    log = _StepLog(self, self._open_log(log_path))
                # The forward pass after the physics steps serves the measurement (if the
                # system needs it) and the log (if the system's log reads forward quantities).
                forward = system.needs_forward(controller) or (log is not None and system.log_needs_forward)

                def stop(k_stop: int, u_held, err) -> None:
                    """End the log with the state at step ``k_stop`` (where ``err`` arose, the
                    controller's command not applied) and the command held, then raise."""
                    if log is not None and np.all(np.isfinite(system.state_vector())):
                        log.step(k_stop * dt_ns, u_held, _FLAG_FRAMES | _FLAG_NO_CONTROLLER)
                    if states is not None:
                        states.append(system.state_vector())
                    raise err

                # The initial state, and warnings before the first step (the counters must start at 0).
                err = self._warning_error(0.0, "before the first step") or self._bad_state(0.0)
                if err is not None:
                    stop(0, u, err)
                measure, apply = system.measure, system.apply
                if self.errors is not None:  # the controller sees the modelled sensors and actuators
                    measure, apply = self.errors.wrap(measure, apply, log.log if log is not None else None, dt_ns)
                meas = measure(0.0)
                # Hot loop: names bound once (a few microseconds a step matter here).
                before, control, physics = system.before_control, controller.step, system.step
                within, ndarray, warned, mj_forward = _within, np.ndarray, self._warnings, mujoco.mj_forward
                log_step = log.step if log is not None else None
                frames_flag = _FLAG_FRAMES
                ushape, clock = u.shape, time.perf_counter
                budget = math.inf if controller_timeout_s is None else float(controller_timeout_s)
                for k in range(n_steps):
                    t_ns = k * dt_ns
                    t = t_ns / 1e9
                    before(t)
                    w0 = clock()
                    try:
                        cmd = control(t, meas)
                    except Exception as exc:  # (a user's law: reported with its name, the log kept)
                        stop(k, u, self._controller_error(t, f"raised {type(exc).__name__}: {exc}"))
                    if clock() - w0 > budget:
                        stop(k, u, self._controller_error(
                            t, f"step took {clock() - w0:.3g} s of wall time (limit {budget:g} s)"))
                    if type(cmd) is not ndarray or cmd.shape != ushape or not within(cmd, ABSURD):
                        err = self._command_error(t, cmd)
                        if err is not None:
                            stop(k, u, err)
                    u = apply(cmd)
                    if record_applied is not None:
                        record_applied(u)
                    if log_step is not None:
                        log_step(t_ns, u, frames_flag if k % frame_every == 0 else 0)
                    if states is not None:
                        states.append(system.state_vector())
                    physics(substeps)
                    if forward:
                        mj_forward(m, d)
                    if warned:  # MuJoCo warned during this step's physics: stops at t (see _on_warning)
                        self._on_warning(t, period)
                    meas = measure((t_ns + dt_ns) / 1e9)
                    if progress is not None and k % progress_every == 0:
                        progress((t_ns + dt_ns) / 1e9, duration)
                k = n_steps
                # The final state, with the last command shown as held.
                if log is not None:
                    # The controller has not seen this state: no controller message for it.
                    log.step(n_steps * dt_ns, u, _FLAG_FRAMES | _FLAG_NO_CONTROLLER | _FLAG_FINAL)
                if states is not None:
                    states.append(system.state_vector())
                self._warning_messages.extend(self._warnings)
                err = self._warning_error(n_steps * dt_ns / 1e9, "by the end")  # (each step was checked: a guard)
                if err is not None:
                    raise err
        except SimulationError as exc:
            status, error = ("failed" if isinstance(exc, ControllerError) else "diverged"), exc
        except (KeyboardInterrupt, mcaplog.Terminated):
            status = "interrupted"
        except BaseException:
            status = "failed"  # (in the log's end record; the exception goes on)
            raise
        finally:
            _warning_route(None)
            summary = self._close_log(log, status) if log is not None else None
        t_end = k * dt_ns / 1e9
        if progress is not None:
            progress(t_end, duration)
        return RunResult(
            scenario=sc, controller=sc.controller.name, status=status,
            t_end=t_end, n_control_steps=k,
            wall_time_s=time.perf_counter() - t0_wall, log_path=Path(log_path) if log_path else None,
            error=error, states=np.array(states) if states is not None else None, _summary=summary,
        )


def run_scenario(scenario: Scenario, log_path=None, **kw) -> RunResult:
    """Build and run ``scenario`` (library entry point used by the CLI)."""
    return Simulation(scenario).run(log_path, **kw)


def recorded_measurements(scenario: Scenario) -> tuple[RunResult, list]:
    """Run ``scenario`` without a log; return the result and every ``(t, measurement)`` the
    controller was given, in order (for controller benchmarks and tests that replay them).
    The recording wraps ``controller.step``."""
    sim = Simulation(scenario)
    seen = []
    original = sim.controller.step

    def recording(t, m):
        seen.append((t, m))
        return original(t, m)

    sim.controller.step = recording
    return sim.run(None), seen
