"""The simulation loop: scenario -> model -> (physics steps, control period) -> logs.

::

    sc = load_scenario("detumble")
    result = Simulation(sc).run("runs/detumble.mcap")

Each control period: measure -> controller.step -> actuators (saturated) -> ``substeps``
physics steps (orbital forces evaluated inside MuJoCo's passive callback at every
integrator stage) -> forward pass at the new state -> divergence check -> log.

A system may offer a compiled loop that does the same, block by block
(``system.native_loop``, e.g. :mod:`tsrsim.systems.dual_arm_loop`); ``run(loop="python")``
forces the Python loop (both write the same bytes, ``tests/test_native_loop.py``).
"""
from __future__ import annotations

import dataclasses
import json
import math
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

import controllers
from tsrsim import __version__
from tsrsim.errors import ScenarioError, SimulationError
from tsrsim.logproc import DeferredSignals as _DeferredSignals
from tsrsim.orbital import ExternalForces, OrbitalForces, OrbitSettings
from tsrsim.scenario import Scenario
from tsrsim.schemas import CONTROLLER_STATE_SCHEMA
from tsrsim.systems import make_system
from tsrsim.visual import BodyFrames

_WARNING_NAMES = {int(v): k for k, v in mujoco.mjtWarning.__members__.items() if k != "mjNWARNING"}


def versions() -> dict[str, str]:
    """Versions of everything that decides a run's numbers."""
    return {
        "tsrsim": __version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


@dataclass
class RunResult:
    """Outcome of one run."""

    scenario: Scenario
    controller: str
    status: str  # "completed", "diverged" or "interrupted"
    t_end: float
    n_control_steps: int
    wall_time_s: float
    log_path: Path | None = None
    error: SimulationError | None = None
    states: np.ndarray | None = None  # (steps + 1, n) when recorded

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
            disabled = tuple(orbit.disabled_bodies) + tuple(getattr(self.system, "orbit_disabled_bodies", ()))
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
            initial=self.system.measure(0.0),
            extra=getattr(self.system, "controller_extra", lambda: {})(),
        )

    # -------------------------------------------------------------- logging
    def _open_log(self, path: Path):
        """Create the log file (a bad path fails here) and write its header."""
        log = self._create_log(path)
        self._write_header(log)
        return log

    def _create_log(self, path: Path):
        from tsrsim import mcaplog

        return mcaplog.LogWriter(path, chunk_size=self.scenario.log.chunk_size_bytes)

    def _write_header(self, log) -> None:
        """Metadata, attachments (scenario, model XML and binary), channels, the scene."""
        from tsrsim import mcaplog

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
        self._ch_ctrl = None
        if self.controller.state():
            self._ch_ctrl = log.channel("/controller/state", "tsrsim.ControllerState", CONTROLLER_STATE_SCHEMA)
        log.write(self._ch_scene, 0, self._frames.scene_update({"sec": mcaplog.RUN_EPOCH_NS // 10**9, "nsec": 0}))

    def _controller_message(self):
        from tsrsim.logproc import controller_message

        return controller_message(self.controller)

    def _log_step(self, log, t_ns: int, u: np.ndarray, frames: bool, controller_msg: dict | None) -> None:
        """Write one control step's messages (in the writer process: from its re-derived state)."""
        self.system.log_step(log, t_ns, u)
        if self._ch_ctrl is not None and controller_msg is not None:
            controller_msg["t"] = t_ns * 1e-9
            log.write(self._ch_ctrl, t_ns, controller_msg)
        if frames:
            log.write_frame_transforms(self._ch_tf, t_ns, self._frames.transforms())

    # ------------------------------------------------------------------ run
    def _check(self, t_expected: float) -> None:
        d = self.data
        # MuJoCo checks qpos, qvel and qacc for NaN, Inf and huge values at every step and, on
        # a bad one, warns and resets the data (time -> 0) instead of raising: time going
        # backwards is the divergence signal (a cheap test; no array reduction per step).
        if d.time < t_expected - 1e-9:
            for i, w in enumerate(d.warning):
                if w.number > 0:
                    text = self._warnings[-1] if self._warnings else f"MuJoCo warning (info {w.lastinfo})"
                    raise SimulationError(t_expected, _WARNING_NAMES.get(i, str(i)), text)
            bad = [n for n, v in zip(self._state_names(), self.system.state_vector()) if not np.isfinite(v)]
            raise SimulationError(t_expected, bad[0] if bad else "state", "non-finite value")

    def _native_runner(self, log, forward: bool, record_states: bool, plain: bool, **timing):
        """The system's compiled block loop for this run (``system.native_loop``), or None:
        only where it does what the Python loop does (no forward pass after the physics steps,
        no recorded states, no system step / before_control hooks, the writer process or no log)."""
        from tsrsim import logproc

        hook = getattr(self.system, "native_loop", None)
        if hook is None or forward or record_states or not plain:
            return None
        if log is not None and not isinstance(log, logproc.ProcessLog):
            return None
        return hook(self.controller, log, **timing)

    def _run_native(self, runner, log, n_steps: int, period: float, progress, progress_every: int,
                    duration: float, u):
        """The control steps through ``runner``, in blocks of the writer's block size (each
        sent when full), stopping where the Python loop calls ``progress``; the Python handlers
        of SIGINT / SIGTERM are deferred to the end of a block (:class:`_DeferredSignals`), so
        an interruption comes between blocks with the log and the step count consistent.
        Returns the last applied command (the Python loop's ``u``); raises what that loop
        raises (SimulationError on divergence, the controller's errors). The step index the
        Python loop's ``k`` would hold is kept in ``self._native_k``, also on an exception."""
        from tsrsim import logproc

        block = log.block.shape[0] if log is not None else logproc._BLOCK_ROWS
        self._native_k = k_next = code = 0
        with _DeferredSignals() as signals:
            while k_next < n_steps:
                stop = min(n_steps, k_next + block - (log.rows if log is not None else 0))
                if progress is not None:  # the Python loop calls progress after step k % every == 0
                    stop = min(stop, -(-k_next // progress_every) * progress_every + 1)
                done, code = runner.run(k_next, stop - k_next)
                if done:
                    u = runner.u
                    k_next += done
                    self._native_k = k_next - 1
                if log is not None and log.rows == block:
                    log._send()
                if code:
                    break
                signals.deliver()  # a safe point: raises KeyboardInterrupt / Terminated if one came
                if progress is not None and self._native_k % progress_every == 0:
                    progress(k_next * period, duration)
            if code:
                if code == runner.DIVERGED:
                    self._check(k_next * period)  # raises the Python loop's SimulationError
                    raise RuntimeError(f"native loop: divergence reported at t = {k_next * period!r} "
                                       "but the data's time did not go back")
                self._native_k = k_next
                self.controller._raise_kernel_error(code, k_next * period)
        return u

    def _state_names(self):
        names = getattr(self.system, "state_names", None)
        return names if names is not None else [f"x{i}" for i in range(self.system.state_vector().size)]

    def run(self, log_path: str | Path | None = None, *, duration: float | None = None,
            progress=None, record_states: bool = False, writer: str = "auto",
            loop: str = "auto") -> RunResult:
        """Run from the initial state; log to ``log_path`` (MCAP) if given.

        Args:
          log_path: MCAP file to write (parent directories are created), or None.
          duration: simulated time, s (default: the scenario's).
          progress: ``progress(t, duration)`` called about 100 times, or None.
          record_states: keep ``system.state_vector()`` of every control step in the result.
          writer: ``"process"`` (a forked writer process encodes the log, see
            :mod:`tsrsim.logproc`), ``"inline"`` (this process), or ``"auto"`` (process where
            ``fork`` exists). Both write the same messages (per topic: times, sequence
            numbers, JSON bytes); chunking may differ.
          loop: ``"auto"`` (the system's compiled block loop where it offers one for this
            controller and writer, see :meth:`_native_runner`; else the Python loop),
            ``"python"`` (always the Python loop) or ``"native"`` (the compiled loop;
            ValueError if unavailable). Both loops give the same log bytes and states.

        Raises nothing for divergence or interruption: the result's ``status`` says, and the
        log is finalised up to that point. (The CLI turns them into exit codes.)
        """
        from tsrsim import logproc, mcaplog

        if writer not in ("auto", "process", "inline"):
            raise ValueError(f"writer: expected 'auto', 'process' or 'inline', got {writer!r}")
        if loop not in ("auto", "python", "native"):
            raise ValueError(f"loop: expected 'auto', 'python' or 'native', got {loop!r}")
        if writer == "auto":
            writer = "process" if logproc.fork_available() else "inline"
        sc = self.scenario
        duration = sc.duration_s if duration is None else float(duration)
        n_steps = int(np.floor(duration / sc.control.period_s + 1e-9))
        substeps = sc.substeps
        m, d = self.model, self.data
        system, controller = self.system, self.controller
        self.system.reset()
        controller.reset()
        log = None
        status, error = "completed", None
        frame_every = max(1, int(round(1.0 / (sc.log.frame_rate_hz * sc.control.period_s))))
        progress_every = max(1, n_steps // 100)
        states = [] if record_states else None
        t0_wall = time.perf_counter()
        k = 0
        u = np.zeros(len(system.actuator_names))
        record_applied = getattr(controller, "record_applied", None)
        # MuJoCo prints its warnings to stderr; collect them for one clear message instead.
        self._warnings = []
        previous_warning = mujoco.get_mju_user_warning()
        mujoco.set_mju_user_warning(lambda msg: self._warnings.append(str(msg).strip()))
        try:
            forces = getattr(system, "external_context", lambda ext: ext)(self.external)
            step = getattr(system, "step", None) or (lambda n: mujoco.mj_step(m, d, n))
            before = getattr(system, "before_control", None)
            with mcaplog.install_sigterm_handler(), forces:
                mujoco.mj_forward(m, d)
                if log_path is not None:
                    log_path = Path(log_path)
                    log_path.parent.mkdir(parents=True, exist_ok=True)
                    if writer == "process":  # the child writes the header, in parallel
                        log = logproc.ProcessLog(self, self._create_log(log_path))
                    else:
                        log = logproc.InlineLog(self, self._open_log(log_path))
                dt_ns = int(round(sc.control.period_s * 1e9))
                # The forward pass after the physics steps serves the measurement and the inline
                # log; a system may say its measurement needs none (the writer process derives
                # what it logs from the state itself).
                prepare = getattr(system, "prepare_measurement", None)
                forward = (prepare is None or prepare(controller)
                           or isinstance(log, logproc.InlineLog))
                meas = system.measure(0.0)
                # Hot loop: names bound once (a few microseconds a step matter here).
                period, measure, apply, control = sc.control.period_s, system.measure, system.apply, controller.step
                log_step = log.step if log is not None else None
                frames_flag = logproc.FLAG_FRAMES
                mj_step, mj_forward = mujoco.mj_step, mujoco.mj_forward
                native_step = getattr(system, "step", None) is None
                runner = None
                if loop != "python":
                    runner = self._native_runner(log, forward, states is not None, before is None and native_step,
                                                 period=period, dt_ns=dt_ns, frame_every=frame_every,
                                                 substeps=substeps)
                    if runner is None and loop == "native":
                        raise ValueError("loop='native': this system, controller or writer has no native loop")
                if runner is not None:
                    try:
                        u = self._run_native(runner, log, n_steps, period, progress, progress_every, duration, u)
                    finally:
                        k = self._native_k  # as the Python loop leaves it, also on an exception
                for k in range(n_steps if runner is None else 0):
                    t = k * period
                    if before is not None:
                        before(t)
                    u = apply(control(t, meas))
                    if record_applied is not None:
                        record_applied(u)  # the saturated command is what acted
                    if log_step is not None:
                        log_step(k * dt_ns, u, frames_flag if k % frame_every == 0 else 0)
                    if states is not None:
                        states.append(system.state_vector())
                    if native_step:
                        mj_step(m, d, substeps)
                    else:
                        step(substeps)
                    if forward:
                        mj_forward(m, d)
                    t_new = (k + 1) * period
                    if d.time < t_new - 1e-9:  # MuJoCo reset the data: diverged (see _check)
                        self._check(t_new)
                    meas = measure(t_new)
                    if progress is not None and k % progress_every == 0:
                        progress(t_new, duration)
                k = n_steps
                # The final state, with the last command shown as held.
                if log is not None:
                    # The controller has not seen this state: no controller message for it.
                    log.step(n_steps * dt_ns, u, logproc.FLAG_FRAMES | logproc.FLAG_NO_CONTROLLER
                             | logproc.FLAG_FINAL)
                if states is not None:
                    states.append(system.state_vector())
                for i, w in enumerate(d.warning):
                    if w.number > 0:
                        raise SimulationError(d.time, _WARNING_NAMES.get(i, str(i)),
                                              self._warnings[-1] if self._warnings else f"info {w.lastinfo}")
        except SimulationError as exc:
            status, error = "diverged", exc
        except (KeyboardInterrupt, mcaplog.Terminated):
            status = "interrupted"
        finally:
            mujoco.set_mju_user_warning(previous_warning)
            if log is not None:
                log.close()
        if progress is not None:
            progress(k * sc.control.period_s, duration)
        return RunResult(
            scenario=sc, controller=sc.controller.name, status=status,
            t_end=k * sc.control.period_s, n_control_steps=k,
            wall_time_s=time.perf_counter() - t0_wall, log_path=Path(log_path) if log_path else None,
            error=error, states=np.array(states) if states is not None else None,
        )


def run_scenario(scenario: Scenario, log_path=None, **kw) -> RunResult:
    """Build and run ``scenario`` (library entry point used by the CLI)."""
    return Simulation(scenario).run(log_path, **kw)


def recorded_measurements(scenario: Scenario) -> tuple[RunResult, list]:
    """Run ``scenario`` without a log; return the result and every ``(t, measurement)`` the
    controller was given, in order (for controller benchmarks and tests that replay them).
    The recording wraps ``controller.step``, so the run takes the Python loop."""
    sim = Simulation(scenario)
    seen = []
    original = sim.controller.step

    def recording(t, m):
        seen.append((t, m))
        return original(t, m)

    sim.controller.step = recording
    return sim.run(None), seen
