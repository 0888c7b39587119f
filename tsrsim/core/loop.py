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

from tsrsim.io.held import signals_held

with signals_held():  # (an interrupt inside numba's C init is printed there as a traceback: tsrsim.io.held)
    import numba

import controllers
from tsrsim import __version__
from tsrsim.errors import ControllerError, LogError, ScenarioError, SimulationError
from tsrsim.core.watchdog import StepTimeout, Watchdog
from tsrsim.core.external_forces import ExternalForces, OrbitalForces, OrbitSettings
from tsrsim.scenario import Scenario
from tsrsim.io.closing import closing
from tsrsim.io.schemas import CONTROLLER_STATE_SCHEMA
from tsrsim.systems import make_system
from tsrsim.io.scene import BodyFrames

_WARNING_NAMES = {int(v): k for k, v in mujoco.mjtWarning.__members__.items() if k != "mjNWARNING"}

#: A command or state component beyond this magnitude (SI units: N, N m, m, rad, m/s, rad/s)
#: or not finite stops the run: MuJoCo's own bound (``mjMAXVAL``), beyond which it zeroes the
#: controls (mjWARN_BADCTRL) or resets the data (mjWARN_BADQPOS / BADQVEL / BADQACC).
ABSURD = float(mujoco.mjMAXVAL)

#: Wall time (s) one ``controller.step`` may take before the run stops with a ControllerError
#: (generous: a compiled law's first call compiles it). A step that does not return is
#: interrupted by tsrsim.core.watchdog (``tsrsim run``: TSRSIM_CONTROLLER_TIMEOUT_S).
CONTROLLER_TIMEOUT_S = 60.0
_TIMED_OUT = "step took longer than its limit: did not return within {:g} s (interrupted)"


@numba.njit(cache=True)
def _within(u, bound):
    """Every element of ``u`` finite and at most ``bound`` in magnitude (a NaN fails)."""
    for x in u.flat:
        if not abs(x) <= bound:
            return False
    return True


# MuJoCo's warning callback is process-global: one router, installed while runs are under
# way, hands each warning to the list of the thread that raised it, shared by that thread's
# runs (several runs may share the process, in threads, and a thread may step several runs in
# turn, each checking the list right after its own physics; docs/decisions/0221-per-data-passive-dispatch.md).
_warning_lock = threading.Lock()
_warning_sinks: dict[int, list] = {}  # thread id -> [runs under way, the list]
_warning_previous = [None]  # the handler installed before the first run


def _route(msg) -> None:
    sink = _warning_sinks.get(threading.get_ident())
    if sink is not None:
        sink[1].append(str(msg).strip())
    elif _warning_previous[0] is not None:
        _warning_previous[0](msg)
    else:
        print(f"WARNING: {msg}", file=sys.stderr)


def _warning_route(on: bool, sink: list | None = None) -> list:
    """A run starts (``on``): the list that collects this thread's MuJoCo warnings; or the run
    of ``sink`` (that list) ends."""
    with _warning_lock:
        if on:
            if not _warning_sinks:
                _warning_previous[0] = mujoco.get_mju_user_warning()
                mujoco.set_mju_user_warning(_route)
            entry = _warning_sinks.setdefault(threading.get_ident(), [0, []])
            entry[0] += 1
            return entry[1]
        for ident, entry in list(_warning_sinks.items()):  # (it may end in another thread)
            if entry[1] is sink:
                entry[0] -= 1
                if entry[0] == 0:
                    del _warning_sinks[ident]
                break
        if not _warning_sinks:
            mujoco.set_mju_user_warning(_warning_previous[0])
            _warning_previous[0] = None
        return sink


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

        log = self._create_log(path)  # (it holds signals until the header's first record)
        try:
            self._write_header(log)
            self._metrics = make_metrics(log.metadata)
            log.tap(self._metrics.update, self._metrics.wants())
            return log
        except BaseException:  # (an interrupt during the header: the file is still finished)
            log.close()
            raise

    @closing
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

    def _on_warning(self, t: float, period: float) -> SimulationError | None:
        """MuJoCo reported a warning (the callback: ``self._warnings`` not empty) during the
        step from ``t``: its SimulationError if it was counted; a message that no counter
        backs (not one of MuJoCo's simulation warnings) is kept, and the run goes on (None)."""
        self._warning_messages.extend(self._warnings)
        self._warnings.clear()
        return self._warning_error(t, _in_step(t, period))

    def _state_names(self):
        return self.system.state_names

    def start(self, log_path: str | Path | None = None, duration: float | None = None, *,
              record_states: bool = False, controller_timeout_s: float | None = CONTROLLER_TIMEOUT_S,
              residual: bool = False, initialize=None, stream: int = 0, commands=None) -> "Run":
        """Begin a run from the initial state: the :class:`Run`, to be stepped one control
        period at a time and finished (:meth:`run` is this, a loop over its steps and its end).

        Args (as :meth:`run`), and:
          residual: an action given to :meth:`Run.step` is added to the controller's command
            (else it replaces it).
          initialize: ``initialize(system)`` called after the system's reset, before the
            controller's (a perturbed initial state), or None.
          stream: the sensor and actuator models' random stream (tsrsim.core.sensors).
          commands: with a log, ``commands(log_writer)`` called once the log is open, returning
            ``write(t_ns, command)``, called at every step with the command as it enters the
            actuators (an environment episode's commands, for replay), or None.
        """
        return Run(self, log_path, duration, record_states=record_states, controller_timeout_s=controller_timeout_s,
                   residual=residual, initialize=initialize, stream=stream, commands=commands)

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
        dt_ns = int(round(sc.control.period_s * 1e9))
        t0_wall = time.perf_counter()
        run, status, summary, late = None, "completed", None, None
        try:
            # Signal handlers can only be set from the main thread: a run in another thread
            # leaves SIGTERM to the main thread's handler.
            main = threading.current_thread() is threading.main_thread()
            with mcaplog.install_sigterm_handler() if main else contextlib.nullcontext():
                run = self.start(log_path, duration, record_states=record_states,
                                 controller_timeout_s=controller_timeout_s)
                if run.error is None:
                    step, n_steps = run.step, run.n_steps
                    progress_every = max(1, n_steps // 100)
                    for k in range(n_steps):
                        if not step():
                            break
                        if progress is not None and k % progress_every == 0:
                            progress((k + 1) * dt_ns / 1e9, duration)
                    else:
                        run.end()
        except (KeyboardInterrupt, mcaplog.Terminated):
            status = "interrupted"
        except StepTimeout:  # (another thread's step interrupted just after it returned)
            status = "failed"
            k_late = run.k if run is not None else 0
            late = self._controller_error(k_late * dt_ns / 1e9, _TIMED_OUT.format(
                math.inf if controller_timeout_s is None else float(controller_timeout_s)))
        except BaseException:
            status = "failed"  # (in the log's end record; the exception goes on)
            raise
        finally:
            if run is not None:
                summary = run.finish(status, last_state=False)
        k = run.k if run is not None else 0
        t_end = k * dt_ns / 1e9
        if progress is not None:
            progress(t_end, duration)
        states = run.states if run is not None else None
        return RunResult(
            scenario=sc, controller=sc.controller.name,
            status=run.status if run is not None and late is None else status,
            t_end=t_end, n_control_steps=k,
            wall_time_s=time.perf_counter() - t0_wall, log_path=Path(log_path) if log_path else None,
            error=late or (run.error if run is not None else None),
            states=np.array(states) if states is not None else None, _summary=summary,
        )


def _status_of(exc: BaseException) -> str:
    """The log's end status of a run that ``exc`` stopped: interrupted (Ctrl-C, SIGTERM/SIGHUP) or failed."""
    from tsrsim.io.log import Terminated

    return "interrupted" if isinstance(exc, (KeyboardInterrupt, Terminated)) else "failed"


def _stopped(action=None) -> bool:
    """The step of a run that has stopped: nothing more happens."""
    return False


class Run:
    """One run under way (:meth:`Simulation.start`): the one implementation of the control step.

    Each :meth:`step` is one control period (module docstring); :meth:`end` logs and checks
    the final state; :meth:`finish` ends the run (the log's end record, the summary). After
    a step that stopped the run (divergence, a controller's fault: ``error``, ``status``),
    its state and the command held are logged and only :meth:`finish` remains.

    Attributes: ``k`` (control steps done), ``meas`` (the measurement the controller sees
    next), ``u`` (the last applied command), ``command`` (the last command before the
    actuators), ``status`` (None while under way), ``error``, ``states`` (if recorded).
    """

    def __init__(self, sim: Simulation, log_path, duration, *, record_states, controller_timeout_s,
                 residual, initialize, stream, commands=None):
        sc = self.scenario = sim.scenario
        self.sim = sim
        self.duration = sc.duration_s if duration is None else float(duration)
        self.n_steps = int(np.floor(self.duration / sc.control.period_s + 1e-9))
        self.dt_ns = dt_ns = int(round(sc.control.period_s * 1e9))  # the clock: step k starts at k * dt_ns ns
        self.period = dt_ns / 1e9
        self.substeps = sc.substeps
        self.residual = residual
        system, controller = self.system, self.controller = sim.system, sim.controller
        self.m, self.d = sim.model, sim.data
        system.reset()
        if initialize is not None:
            initialize(system)
        controller.reset()
        self.log = None
        self.k, self.status, self.error, self.summary = 0, None, None, None
        self._ended = self.closed = False
        self.frame_every = max(1, int(round(1.0 / (sc.log.frame_rate_hz * sc.control.period_s))))
        self.states = [] if record_states else None
        self.u = np.zeros(len(system.actuator_names))
        self.command = self.u
        # The one optional controller hook: told the saturated command, which is what acted.
        self.record_applied = getattr(controller, "record_applied", None)
        # MuJoCo prints its warnings to stderr; collect them for one clear message instead.
        # mj_warning calls this for a warning whose counter is 0 (its first): with the counters
        # zero at the start (checked), every warning of the run comes through it, so a
        # non-empty list is the step's test (the list is shared by this thread's runs: each
        # checks it right after its own physics).
        sim._warnings = self.warned = _warning_route(True)
        sim._warning_messages = []
        self._external = system.external_context(sim.external)
        self._external.__enter__()
        self.budget = math.inf if controller_timeout_s is None else float(controller_timeout_s)
        self._watch = Watchdog(self.budget).__enter__()  # (a step that does not return: interrupted)
        try:
            mujoco.mj_forward(self.m, self.d)
            if log_path is not None:
                log_path = Path(log_path)
                log_path.parent.mkdir(parents=True, exist_ok=True)
                # (no interrupt is handled between the return and the stores: the writer
                # is never lost on its way here; docs/decisions/0306)
                step_log = _StepLog(sim, None)
                step_log.log = sim._open_log(log_path)
                self.log = step_log
            self.write_command = commands(self.log.log) if commands is not None and self.log is not None else None
            self.log_path = log_path
            # The forward pass after the physics steps serves the measurement (if the
            # system needs it) and the log (if the system's log reads forward quantities).
            self.forward = system.needs_forward(controller) or (self.log is not None and system.log_needs_forward)
            # Hot path: names bound once (a few microseconds a step matter here).
            self.before, self.control, self.physics = system.before_control, controller.step, system.step
            self.log_step = self.log.step if self.log is not None else None
            self.ushape = self.u.shape
            # The initial state, and warnings before the first step (the counters must start at 0).
            err = sim._warning_error(0.0, "before the first step") or sim._bad_state(0.0)
            if err is not None:
                self.measure, self.apply = system.measure, system.apply
                self.meas = system.measure(0.0)  # (for an environment's observation; not logged)
                self._stop(err)
                return
            measure, apply = system.measure, system.apply
            if sim.errors is not None:  # the controller sees the modelled sensors and actuators
                measure, apply = sim.errors.wrap(measure, apply, self.log.log if self.log is not None else None,
                                                 dt_ns, stream=stream)
            self.measure, self.apply = measure, apply
            self.meas = measure(0.0)
            self._bind_step()
        except BaseException as exc:
            self._close(_status_of(exc))
            raise

    def _bind_step(self) -> None:
        """Make this run's :meth:`step`: a closure over the hot path's names, bound once (a
        method reading ~25 attributes a step cost ~1 us more, a few % of a control period)."""
        run, sim, system = self, self.sim, self.system
        dt_ns, period, substeps, ushape, budget = self.dt_ns, self.period, self.substeps, self.ushape, self.budget
        before, control, apply, measure, physics = self.before, self.control, self.apply, self.measure, self.physics
        record_applied, log_step, states, frame_every = self.record_applied, self.log_step, self.states, self.frame_every
        forward, m, d, warned, residual = self.forward, self.m, self.d, self.warned, self.residual
        write_command, slot = self.write_command, self._watch.slot
        within, ndarray, clock, mj_forward, stop, frames_flag = _within, np.ndarray, time.perf_counter, \
            mujoco.mj_forward, self._stop, _FLAG_FRAMES

        def step(action: np.ndarray | None = None) -> bool:
            k = run.k
            t_ns = k * dt_ns
            t = t_ns / 1e9
            before(t)
            if action is None or residual:
                w0 = slot[0] = clock()
                try:
                    cmd = control(t, run.meas)
                    slot[0] = 0.0
                except StepTimeout:  # (the watchdog: the step did not return within the limit)
                    slot[0] = 0.0
                    return stop(sim._controller_error(t, _TIMED_OUT.format(budget)))
                except Exception as exc:  # (a user's law: reported with its name, the log kept)
                    slot[0] = 0.0
                    return stop(sim._controller_error(t, f"raised {type(exc).__name__}: {exc}"))
                if clock() - w0 > budget:
                    return stop(sim._controller_error(
                        t, f"step took {clock() - w0:.3g} s of wall time (limit {budget:g} s)"))
                if action is not None:
                    cmd = cmd + action
            else:
                cmd = action
            if type(cmd) is not ndarray or cmd.shape != ushape or not within(cmd, ABSURD):
                err = sim._command_error(t, cmd)
                if err is not None:
                    return stop(err)
            run.command = cmd
            if write_command is not None:
                write_command(t_ns, cmd)
            run.u = u = apply(cmd)
            if record_applied is not None:
                record_applied(u)
            if log_step is not None:
                log_step(t_ns, u, frames_flag if k % frame_every == 0 else 0)
            if states is not None:
                states.append(system.state_vector())
            physics(substeps)
            if forward:
                mj_forward(m, d)
            if warned:  # MuJoCo warned during this step's physics: stops at t (see Simulation._on_warning)
                err = sim._on_warning(t, period)
                if err is not None:
                    return stop(err)
            run.k = k + 1
            run.meas = measure((t_ns + dt_ns) / 1e9)
            return True

        step.__doc__ = Run.step.__doc__
        self.step = step

    def step(self, action: np.ndarray | None = None) -> bool:
        """Control step ``k``: the controller's command (``action``, a float array of the
        actuators' shape: added to it in residual mode, else the command itself), checked,
        through the actuators, logged; the physics; the forward pass; MuJoCo's warnings; the
        next measurement. False if the run stopped at this step (``error``, ``status``).
        (Each run's own, made by ``_bind_step`` at its start; this stands for it.)"""
        return False  # (replaced at the run's start; a run stopped at its start steps no more)

    def _stop(self, err: SimulationError) -> bool:
        """End the log with the state at step ``k`` (where ``err`` arose, the controller's
        command not applied) and the command held; the run stops there."""
        if self.log is not None and np.all(np.isfinite(self.system.state_vector())):
            self.log.step(self.k * self.dt_ns, self.u, _FLAG_FRAMES | _FLAG_NO_CONTROLLER)
        if self.states is not None:
            self.states.append(self.system.state_vector())
        self.error, self.status = err, ("failed" if isinstance(err, ControllerError) else "diverged")
        self.step = _stopped  # (nothing after a stop)
        return False

    def end(self) -> None:
        """The final state, with the last command shown as held, logged (the controller has
        not seen it: no controller message) and recorded; MuJoCo's warnings checked (a guard:
        each step was checked). Once; nothing after a stop."""
        if self._ended or self.error is not None:
            return
        self._ended = True
        t_ns = self.k * self.dt_ns
        if self.log is not None:
            self.log.step(t_ns, self.u, _FLAG_FRAMES | _FLAG_NO_CONTROLLER | _FLAG_FINAL)
        if self.states is not None:
            self.states.append(self.system.state_vector())
        sim = self.sim
        sim._warning_messages.extend(self.warned)
        self.warned.clear()
        err = sim._warning_error(t_ns / 1e9, "by the end")
        if err is not None:
            self.error, self.status = err, "diverged"

    @closing
    def finish(self, status: str = "completed", *, last_state: bool = True) -> dict | None:
        """End the run (once): the final state (:meth:`end`, unless ``last_state`` is False,
        e.g. after an interruption) and the log closed with the run's end record: ``status``
        ("completed", "interrupted", "failed"), or the stop's. The summary (None without a log)."""
        if self.closed:
            return self.summary
        try:
            if last_state:
                self.end()
        except BaseException as exc:
            self._close(_status_of(exc))
            raise
        return self._close(self.status if self.error is not None else status)

    @closing
    def _close(self, status: str) -> dict | None:
        self.closed, self.status = True, status
        try:
            _warning_route(False, self.warned)
            self._watch.__exit__(None, None, None)
            self._external.__exit__(None, None, None)
        finally:
            if self.log is not None:
                self.summary = self.sim._close_log(self.log, status)
        return self.summary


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
