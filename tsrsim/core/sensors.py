"""Sensors and actuators that can be wrong: measurement and actuator error models.

The scenario's ``sensors`` block names fields of the system's measurement (the dataclass its
``measure`` returns: found with :func:`dataclasses.fields`, never by system name) and gives
each a model; ``actuators`` gives the command's. Everything is off by default, and a run
whose models are off calls the system's own ``measure`` and ``apply`` (nothing wrapped).
Equations (docs/model/sensors-and-actuators.md), at control step k of period h:

* measurement ``y_k = Q(x_k + b_k + w_k)`` with white noise ``w_k ~ N(0, noise_std^2)``, a
  first-order Gauss-Markov bias ``b_{k+1} = phi b_k + bias_sigma sqrt(1 - phi^2) n_k``,
  ``phi = exp(-h / bias_tau_s)``, ``b_0 ~ N(0, bias_sigma^2)`` (stationary from the start; no
  tau: a constant bias), ``Q(y) = quantum * round(y / quantum)``; the controller is given
  ``y_{max(k - delay_steps, 0)}``;
* command ``u = lag((1 + scale_error) D(c)) + v_k`` before the system's limits, with the dead
  zone ``D(c) = c - d sign(c)`` for ``|c| > d``, else 0; the first-order lag of time constant
  T with the command held over the period, what acts being the lag's mean over the period
  (``x`` the lag's output at the period's start, ``a = exp(-h / T)``):
  ``u_lag = v + (x - v) (T / h) (1 - a)``, then ``x <- v + (x - v) a``; white noise
  ``v_k ~ N(0, noise_std^2)`` held over the period.

Each source (a field's noise, its bias; the actuators' noise) has its own
``numpy.random.Generator`` from ``SeedSequence(scenario.seed, spawn_key=(SPAWN_DOMAIN,
crc32(source name), stream))``: adding a source never changes another's numbers, and the same
seed gives the same streams (docs/decisions/0361-error-models-at-the-loop-boundary.md).
"""
from __future__ import annotations

import dataclasses
import math
import zlib
from collections import deque

import numpy as np

from tsrsim.errors import ScenarioError

#: the first word of every error model's spawn key (the campaign sampler uses 0, 1, 2)
SPAWN_DOMAIN = 0x5E15

#: the log channel of the measured (and true) values of the modelled fields
MEASUREMENT_TOPIC = "/measurement"


def generator(seed: int, source: str, stream: int = 0) -> np.random.Generator:
    """The generator of error source ``source`` (e.g. ``"sensors.q.noise"``) for ``seed``;
    ``stream``: a further index (an environment's episode; 0 for a run)."""
    key = (SPAWN_DOMAIN, zlib.crc32(source.encode()), int(stream))
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(int(seed), spawn_key=key)))


def measurement_fields(measurement) -> dict[str, tuple[int, ...]]:
    """The numeric fields of a measurement dataclass: name -> shape (``()`` for a float)."""
    out = {}
    for f in dataclasses.fields(measurement):
        v = getattr(measurement, f.name)
        if f.name == "t" or isinstance(v, bool) or v is None:
            continue
        if isinstance(v, (float, np.floating)):
            out[f.name] = ()
        elif isinstance(v, np.ndarray) and v.dtype.kind == "f":
            out[f.name] = v.shape
    return out


def _param(value, shape, source: str, key: str) -> np.ndarray:
    """A scalar or per-component list as a float array of ``shape``."""
    a = np.asarray(value, dtype=float)
    if a.ndim == 1 and a.size == math.prod(shape) and len(shape) > 1:
        return a.reshape(shape)
    try:
        return np.broadcast_to(a, shape).astype(float)
    except ValueError:
        raise ScenarioError(source, key, f"expected a number or a list of {math.prod(shape)} values "
                                         f"(the field's shape {shape}), got {len(a)}") from None


class _Sensor:
    """One field's model: noise, bias, quantisation, delay."""

    def __init__(self, name: str, cfg, shape, h: float, source: str):
        key = f"sensors.{name}"
        self.name, self.shape, self.scalar = name, shape, shape == ()
        self.noise = _param(cfg.noise_std, shape, source, f"{key}.noise_std")
        self.sigma = _param(cfg.bias_sigma, shape, source, f"{key}.bias_sigma")
        if cfg.bias_tau_s is None:
            self.phi = np.ones(shape)
        else:
            self.phi = np.exp(-h / _param(cfg.bias_tau_s, shape, source, f"{key}.bias_tau_s"))
        self.drive = self.sigma * np.sqrt(1.0 - self.phi ** 2)
        self.q = _param(cfg.quantum, shape, source, f"{key}.quantum")
        self.delay = int(cfg.delay_steps)
        self.has_noise, self.has_bias = bool(self.noise.any()), bool(self.sigma.any())
        self.has_q, self.has_drive = bool(self.q.any()), bool(self.drive.any())
        self.q_div = np.where(self.q > 0, self.q, 1.0)

    def start(self, seed: int, stream: int) -> None:
        self.rng_noise = generator(seed, f"sensors.{self.name}.noise", stream)
        self.rng_bias = generator(seed, f"sensors.{self.name}.bias", stream)
        self.b = self.sigma * self.rng_bias.standard_normal(self.shape) if self.has_bias else None
        self.queue = deque(maxlen=self.delay + 1)

    def __call__(self, x):
        y = np.array(x, dtype=float)  # (a copy: the truth is kept)
        if self.has_noise:
            y += self.noise * self.rng_noise.standard_normal(self.shape)
        if self.has_bias:
            y += self.b
            if self.has_drive:
                self.b = self.phi * self.b + self.drive * self.rng_bias.standard_normal(self.shape)
        if self.has_q:
            y = np.where(self.q > 0, self.q * np.round(y / self.q_div), y)
        q = self.queue
        q.append(y)
        out = q[0]  # y_{k - delay}, or the first one while fewer were taken
        return float(out) if self.scalar else out


class _Actuators:
    """The command's model: dead zone, scale factor, lag, noise."""

    def __init__(self, cfg, n: int, h: float, source: str):
        shape = (n,)
        self.dead = _param(cfg.dead_zone, shape, source, "actuators.dead_zone")
        self.gain = 1.0 + _param(cfg.scale_error, shape, source, "actuators.scale_error")
        T = _param(cfg.lag_s, shape, source, "actuators.lag_s")
        self.has_lag = bool(T.any())
        a = np.exp(-h / np.where(T > 0, T, 1.0))
        self.a = np.where(T > 0, a, 0.0)
        self.mean_weight = np.where(T > 0, T / h * (1.0 - a), 0.0)  # (x - v) weight in the period's mean
        self.noise = _param(cfg.noise_std, shape, source, "actuators.noise_std")
        self.has_noise = bool(self.noise.any())
        self.shape = shape

    def start(self, seed: int, stream: int) -> None:
        self.rng = generator(seed, "actuators.noise", stream)
        self.x = np.zeros(self.shape)  # the lag's output: the actuator at rest

    def __call__(self, c):
        c = np.asarray(c, dtype=float)
        v = np.sign(c) * np.maximum(np.abs(c) - self.dead, 0.0) * self.gain
        if self.has_lag:
            dx = self.x - v
            u = v + dx * self.mean_weight
            self.x = v + dx * self.a
        else:
            u = v
        if self.has_noise:
            u = u + self.noise * self.rng.standard_normal(self.shape)
        return u


def _with(m, seen: dict):
    """A copy of measurement ``m`` with the fields of ``seen`` replaced (the truth kept)."""
    if hasattr(m, "__dict__") and not hasattr(type(m), "__slots__"):
        out = object.__new__(type(m))
        out.__dict__.update(m.__dict__)
        out.__dict__.update(seen)
        return out
    return dataclasses.replace(m, **seen)


class ErrorModels:
    """The scenario's sensor and actuator models for one system.

    Args:
      scenario: the validated scenario (its ``sensors``, ``actuators``, ``seed``, control period).
      measurement: one measurement of the system (its fields' names and shapes).
      n_actuators: the command's size.

    Raises ScenarioError for a field the measurement does not have (the key, the fields listed)
    or a per-component list of the wrong size.
    """

    def __init__(self, scenario, measurement, n_actuators: int):
        source = scenario.name
        h = scenario.control.period_s
        self.seed = scenario.seed
        fields = measurement_fields(measurement)
        self.sensors = []
        for name, cfg in scenario.sensors.items():
            if name not in fields:
                raise ScenarioError(source, f"sensors.{name}", f"not a numeric field of the "
                                                               f"{type(measurement).__name__}; expected one of: "
                                                               f"{', '.join(fields)}")
            self.sensors.append(_Sensor(name, cfg, fields[name], h, source))
        act = scenario.actuators
        off = type(act)()
        self.actuators = _Actuators(act, n_actuators, h, source) if act != off else None

    @property
    def active(self) -> bool:
        return bool(self.sensors) or self.actuators is not None

    def first(self, measurement, stream: int = 0):
        """The measurement the controller is first given, from the true ``measurement`` at
        t = 0: every sensor's first sample with its generators fresh (what the wrapped
        ``measure(0.0)`` of a run with ``stream`` returns). The models' state is left as a run's
        start leaves it, and :meth:`wrap` starts them again, so drawing it shifts no stream."""
        if not self.sensors:
            return measurement
        for s in self.sensors:
            s.start(self.seed, stream)
        return _with(measurement, {s.name: s(getattr(measurement, s.name)) for s in self.sensors})

    def wrap(self, measure, apply, log=None, dt_ns: int = 0, stream: int = 0):
        """``(measure, apply)`` with the models in front (the given ones while they are off),
        their state and generators reset: a run's start. ``log``: a LogWriter for the
        :data:`MEASUREMENT_TOPIC` messages (the k-th measurement at ``k * dt_ns``), or None."""
        if self.actuators is not None:
            acts = self.actuators
            acts.start(self.seed, stream)

            def apply_(command, _apply=apply, _acts=acts):
                return _apply(_acts(command))
        else:
            apply_ = apply
        if not self.sensors:
            return measure, apply_
        sensors = self.sensors
        for s in sensors:
            s.start(self.seed, stream)
        names = [s.name for s in sensors]
        write = None
        if log is not None:
            write = self._channel(log, names, dt_ns)
        count = [0]

        def measure_(t, _measure=measure, _sensors=sensors):
            m = _measure(t)
            seen = {s.name: s(getattr(m, s.name)) for s in _sensors}
            if write is not None:
                write(count[0], m, seen)
            count[0] += 1
            return _with(m, seen)

        return measure_, apply_

    def _channel(self, log, names, dt_ns):
        """The write function of the /measurement channel (protobuf: t, measured.<field>,
        truth.<field>, each flattened)."""
        shapes = {s.name: s.shape for s in self.sensors}

        def flat(v):
            return float(v) if np.ndim(v) == 0 else np.asarray(v, dtype=float).ravel()

        template = {"t": 0.0, "measured": {n: flat(np.zeros(shapes[n])) for n in names},
                    "truth": {n: flat(np.zeros(shapes[n])) for n in names}}
        schema = {"type": "object", "title": "tsrsim.Measurement",
                  "description": "the modelled measurement fields as the controller saw them (measured) "
                                 "and as they were (truth), flattened row-major",
                  "properties": {"t": {"type": "number"}, "measured": {"type": "object"},
                                 "truth": {"type": "object"}}}
        ch = log.channel(MEASUREMENT_TOPIC, "tsrsim.Measurement", schema, fields=template)

        def write(k, m, seen):
            t_ns = k * dt_ns
            log.write(ch, t_ns, {"t": t_ns / 1e9, "measured": {n: flat(seen[n]) for n in names},
                                 "truth": {n: flat(getattr(m, n)) for n in names}})

        return write
