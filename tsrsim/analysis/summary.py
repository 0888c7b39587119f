"""Run metrics recomputed from an MCAP log alone (``tsrsim summary``), read by streaming:
each topic's fields are built as arrays in one pass (LogReader.columns), memory bounded by
the arrays of the fields used."""
from __future__ import annotations

import json
import math

import numpy as np

from tsrsim.errors import LogError
from tsrsim.io.log import LogReader, read_log


def _first(log: LogReader, topic: str) -> dict | None:
    """The first message of ``topic``, or None (no such topic, or no messages)."""
    first = log.first(topic) if topic in log.topics else None
    return None if first is None else first[1]


def _need(log: LogReader, topic: str, keys: list[str]) -> list[np.ndarray]:
    """The arrays of ``keys`` over ``topic`` (LogError if it has no messages)."""
    if _first(log, topic) is None:
        raise LogError(f"{log.path}: no messages on '{topic}'; not a complete tsrsim log of this system")
    return [np.asarray(v, dtype=float) for v in log.columns(topic, keys)[1]]


def dual_arm_metrics(log: LogReader) -> dict:
    """Momentum, energy, target spin and base attitude metrics of a dual-arm run."""
    t, P, Lz, L, ke, rate, att = _need(log, "/dual_arm/momentum", [
        "t", "P", "L_z", "L", "kinetic_energy", "target_rate", "base_attitude_error"])
    out = {
        "duration_s": float(t[-1] - t[0]),
        "angular_momentum_initial": float(Lz[0]),
        "angular_momentum_final": float(Lz[-1]),
        "angular_momentum_norm_final": float(np.linalg.norm(L[-1])),
        "linear_momentum_drift": float(np.max(np.linalg.norm(P - P[0], axis=1))),
        "energy_initial_J": float(ke[0]),
        "energy_final_J": float(ke[-1]),
        "energy_drift_rel": float(np.max(np.abs(ke - ke[0])) / abs(ke[0])) if ke[0] else float("nan"),
        "target_rate_initial": float(rate[0]),
        "target_rate_final": float(rate[-1]),
        "base_attitude_error_final": float(abs(att[-1])),
        "base_attitude_error_max": float(np.max(np.abs(att))),
        "momentum_reduction": float(1.0 - abs(Lz[-1]) / abs(Lz[0])) if Lz[0] else float("nan"),
    }
    out.update(_command_metrics(log, "/dual_arm/command"))
    out.update(_sliding_metrics(log))
    return out


def _command_metrics(log: LogReader, topic: str) -> dict:
    """Peak |u| and total variation per second (a chattering measure) per actuator."""
    first = _first(log, topic)
    if first is None:
        return {}
    names = list(first["u"])
    _, (t, *cols) = log.columns(topic, ["t"] + [f"u.{n}" for n in names])
    u = np.stack([np.asarray(c, dtype=float) for c in cols], axis=1)
    span = t[-1] - t[0]
    tv = np.sum(np.abs(np.diff(u, axis=0)), axis=0) / span if span > 0 else np.zeros(len(names))
    return {
        "torque_peak": {n: float(v) for n, v in zip(names, np.max(np.abs(u), axis=0))},
        "torque_total_variation": {n: float(v) for n, v in zip(names, tv)},
    }


def _sliding_metrics(log: LogReader) -> dict:
    """Time after which every |s_i| stays below eps_i (None if never or no sliding variables)."""
    topic = "/controller/state"
    first = _first(log, topic)
    gains = log.metadata.get("controller_gains", {})
    out = {"sliding_settle_time_s": None}
    if first is not None and "e" in first:
        e0 = log.series(topic, "e.0")[1]
        out["base_tracking_error_final"] = float(abs(e0[-1]))  # |theta_d - theta_b|, rad
    if first is None or "s" not in first or "eps" not in gains:
        return out
    eps = np.array(json.loads(gains["eps"]), dtype=float)
    t, s = (np.asarray(v, dtype=float) for v in log.columns(topic, ["t", "s"])[1])
    outside = np.any(~(np.abs(s) < eps), axis=1)  # NaN counts as outside
    if not outside.any():
        settle = float(t[0])
    elif outside[-1]:
        settle = None
    else:
        settle = float(t[np.nonzero(outside)[0][-1] + 1])
    out.update(sliding_settle_time_s=settle, sliding_max_abs=[float(v) for v in np.max(np.abs(s), axis=0)])
    return out


def _settle_time(t: np.ndarray, err: np.ndarray, band: float):
    """First time after which |err| stays within ``band`` to the end (None if outside at the end)."""
    outside = ~(np.abs(err) <= band)
    if not outside.any():
        return float(t[0])
    if outside[-1]:
        return None
    return float(t[np.nonzero(outside)[0][-1] + 1])


#: the places of the closing fingers a and b (docs/model/tsr.md): their first touch starts the grasp
GRASP_PLACES = ("a0a1", "a1a2", "b0b1", "b1b2")


def _grasp_time(log: LogReader):
    """First time (s) a closing finger (a or b) touches the handle, or None."""
    if "/tsr/contact" not in log.topics:
        return None
    for _, m in log.iter_messages("/tsr/contact"):
        act = m.get("active", {})
        if any(act.get(p) for p in GRASP_PLACES):
            return float(m["t"])
    return None


def tsr_metrics(log: LogReader) -> dict:
    """Capture metrics of a tethered-space-robot run (issue 5, docs/model/tsr.md)."""
    t, = _need(log, "/tsr/state", ["t"])
    r_t, yaw = _need(log, "/tsr/target", ["r_O", "psi_t"])
    out = {
        "duration_s": float(t[-1] - t[0]),
        "target_yaw_final_deg": float(np.degrees(yaw[-1] - yaw[0])),
        "target_max_dx_m": float(np.max(np.abs(r_t[:, 0] - r_t[0, 0]))),
        "target_max_displacement_m": float(np.max(np.linalg.norm(r_t - r_t[0], axis=1))),
    }
    if _first(log, "/tsr/command") is not None:
        T = log.series("/tsr/command", "T")[1]
        out["tension_min_N"] = float(np.min(T))
        out["tension_max_N"] = float(np.max(T))
    grasp = _grasp_time(log)
    out["grasp_time_s"] = grasp
    ctrl = _first(log, "/controller/state")
    if ctrl is not None and "e" in ctrl:
        # (l, alpha, psi) errors xi_d - xi
        tc, e = (np.asarray(v, dtype=float) for v in log.columns("/controller/state", ["t", "e"])[1])
        out["length_settle_time_s"] = _settle_time(tc, e[:, 0], 0.01)
        out["alpha_settle_time_s"] = _settle_time(tc, e[:, 1], np.radians(0.01))
        out["psi_settle_time_s"] = _settle_time(tc, e[:, 2], np.radians(0.01))
        # The same, on the approach only: up to the first touch of the closing fingers.
        pre = tc < grasp if grasp is not None else np.ones(tc.shape, dtype=bool)
        if pre.any():
            out["length_settle_before_grasp_s"] = _settle_time(tc[pre], e[pre, 0], 0.01)
            out["alpha_settle_before_grasp_s"] = _settle_time(tc[pre], e[pre, 1], np.radians(0.01))
            out["psi_settle_before_grasp_s"] = _settle_time(tc[pre], e[pre, 2], np.radians(0.01))
        if grasp is not None and pre.any():
            k = int(np.nonzero(pre)[0][-1])  # the last controller step before the grasp
            out["psi_error_at_grasp_deg"] = float(np.degrees(e[k, 2]))
            out["length_error_at_grasp_m"] = float(e[k, 0])
        # Overshoot: the largest excursion of alpha past its reference, opposite to the initial error.
        e_a = -e[:, 1]  # alpha - alpha_d
        s0 = np.sign(e_a[0]) if e_a[0] != 0 else 1.0
        past = -s0 * e_a
        out["alpha_overshoot_deg"] = float(-s0 * np.degrees(max(0.0, past.max())))
        tail = tc >= tc[-1] - 5.0
        out["length_steady_error_m"] = float(np.mean(np.abs(e[tail, 0])))
        out["alpha_error_final_deg"] = float(np.degrees(e[-1, 1]))
        out["psi_error_final_deg"] = float(np.degrees(e[-1, 2]))
    else:
        out.update(length_settle_time_s=None, alpha_settle_time_s=None, psi_settle_time_s=None)
    con = _first(log, "/tsr/contact")
    if con is not None:
        names = list(con["F_N"])
        _, (tcon, *forces) = log.columns("/tsr/contact", ["t"] + [f"F_N.{n}" for n in names])
        tcon = np.asarray(tcon, dtype=float)
        F = np.stack([np.asarray(f, dtype=float) for f in forces], axis=1)  # (k, 7, 3)
        mag = np.linalg.norm(F[:, :, :2], axis=2)
        active = mag > 0.0
        # A contact = an onset (inactive -> active) of a place.
        onsets = active[1:] & ~active[:-1]
        counts = onsets.sum(axis=0) + active[0]
        dt = np.diff(tcon, append=tcon[-1])
        total = np.linalg.norm(F[:, :, :2].sum(axis=1), axis=1)
        out["contact_count"] = {n: int(c) for n, c in zip(names, counts)}
        out["contact_count_after_20s"] = {n: int(c) for n, c in zip(names, onsets[tcon[1:] >= 20.0].sum(axis=0))}
        out["impact_force_peak_N"] = float(mag.max()) if mag.size else 0.0
        out["impact_force_peak_by_place_N"] = {n: float(v) for n, v in zip(names, mag.max(axis=0))}
        out["force_rms_N"] = float(np.sqrt(np.mean(total**2)))
        out["impulse_total_Ns"] = float(np.sum(mag.sum(axis=1) * dt))
    last = None
    if "/tsr/capture" in log.topics:
        for last in log.iter_messages("/tsr/capture"):
            pass
    if last is not None:
        out["captured"] = bool(last[1]["captured"])
        out["caged"] = bool(last[1].get("caged", False))
        out["capture_detail"] = last[1].get("detail", "")
    return out


_SYSTEM_METRICS = {"dual_arm": dual_arm_metrics, "tsr": tsr_metrics}


def summarize(path) -> dict:
    """Metrics of the run logged in ``path`` (a dict of JSON-ready values)."""
    log = read_log(path)
    meta = log.metadata.get("tsrsim")
    if meta is None:
        raise LogError(f"{path}: no 'tsrsim' metadata record; not a tsrsim log")
    system = meta.get("system")
    fn = _SYSTEM_METRICS.get(system)
    if fn is None:  # a plug-in's system: its metrics, or the common keys only (metrics None)
        from tsrsim import systems

        try:
            ref = systems.get(system).metrics
        except systems.UnknownSystemError:
            raise LogError(f"{path}: unknown system {system!r} in metadata") from None
        fn = systems.load(ref) if ref else (lambda log: {})
    out = {"scenario": meta.get("scenario"), "system": system, "controller": meta.get("controller"),
           "truncated": None}
    out.update(fn(log))
    out["truncated"] = log.truncated  # (damage inside a chunk is found while reading)
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}


def format_table(metrics: dict) -> str:
    """A two-column plain-text table of ``metrics``."""
    rows = []
    for k, v in metrics.items():
        if isinstance(v, float):
            s = f"{v:.6g}"
        elif isinstance(v, dict):
            s = ", ".join(f"{a}={b:.4g}" if isinstance(b, float) else f"{a}={b}" for a, b in v.items())
        else:
            s = str(v)
        rows.append((k, s))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {s}" for k, s in rows)
