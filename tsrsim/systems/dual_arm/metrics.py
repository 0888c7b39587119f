"""Summary metrics of a dual-arm detumble run (tsrsim.analysis.summary): momentum, energy,
target spin, base attitude, torques and the sliding variables, from the records in batches."""
from __future__ import annotations

import json

import numpy as np

from tsrsim.analysis.summary import Metrics, SettleTime
from tsrsim.errors import LogError

_MOMENTUM, _CTRL = "/dual_arm/momentum", "/controller/state"


class DualArmMetrics(Metrics):
    topics = (_MOMENTUM, _CTRL)
    command_keys = ("torque_peak", "torque_total_variation")
    units = {
        "angular_momentum_initial": "N m s", "angular_momentum_final": "N m s",
        "angular_momentum_norm_final": "N m s", "linear_momentum_drift": "N s",
        "energy_drift_rel": "", "target_rate_initial": "rad/s", "target_rate_final": "rad/s",
        "base_attitude_error_final": "rad", "base_attitude_error_max": "rad", "momentum_reduction": "",
        "torque_peak": "N m", "torque_total_variation": "N m/s", "base_tracking_error_final": "rad",
        "sliding_max_abs": "rad/s",
    }

    def __init__(self, metadata):
        super().__init__(metadata)
        self._first = None  # the first momentum record's values
        self._last = None
        self._p_drift = self._e_drift = self._att_max = 0.0
        self._ctrl_seen = False
        self._has_e = self._has_s = False
        self._e0_last = None
        gains = metadata.get("controller_gains", {})
        self._eps = np.array(json.loads(gains["eps"]), dtype=float) if "eps" in gains else None
        self._settle = SettleTime(self._eps, strict=True) if self._eps is not None else None
        self._s_max = None

    def update(self, batches):
        super().update(batches)
        m = batches.get(_MOMENTUM)
        if m is not None and len(m):
            t, P, Lz, L, ke = m["t"], m["P"], m["L_z"], m["L"], m["kinetic_energy"]
            rate, att = m["target_rate"], m["base_attitude_error"]
            if self._first is None:
                self._first = {"t": float(t[0]), "P": P[0].copy(), "L_z": float(Lz[0]), "ke": float(ke[0]),
                               "rate": float(rate[0])}
            f = self._first
            self._p_drift = max(self._p_drift, float(np.max(np.linalg.norm(P - f["P"], axis=1))))
            self._e_drift = max(self._e_drift, float(np.max(np.abs(ke - f["ke"]))))
            self._att_max = max(self._att_max, float(np.max(np.abs(att))))
            self._last = {"t": float(t[-1]), "L_z": float(Lz[-1]), "L": L[-1].copy(), "ke": float(ke[-1]),
                          "rate": float(rate[-1]), "att": float(att[-1])}
        c = batches.get(_CTRL)
        if c is not None and len(c):
            if not self._ctrl_seen:  # the first controller record decides what it has
                self._ctrl_seen = True
                self._has_e, self._has_s = "e" in c.cols, "s" in c.cols
            if self._has_e:
                self._e0_last = float(c["e.0"][-1])
            if self._has_s and self._settle is not None:
                s = c["s"]
                self._settle.update(c["t"], s)
                peak = np.max(np.abs(s), axis=0)
                self._s_max = peak if self._s_max is None else np.maximum(self._s_max, peak)

    def result(self):
        f, last = self._first, self._last
        if f is None:
            raise LogError(f"no messages on '{_MOMENTUM}'; not a complete tsrsim log of this system")
        Lz0, ke0 = f["L_z"], f["ke"]
        out = {
            "duration_s": last["t"] - f["t"],
            "angular_momentum_initial": Lz0,
            "angular_momentum_final": last["L_z"],
            "angular_momentum_norm_final": float(np.linalg.norm(last["L"])),
            "linear_momentum_drift": self._p_drift,
            "energy_initial_J": ke0,
            "energy_final_J": last["ke"],
            "energy_drift_rel": self._e_drift / abs(ke0) if ke0 else float("nan"),
            "target_rate_initial": f["rate"],
            "target_rate_final": last["rate"],
            "base_attitude_error_final": abs(last["att"]),
            "base_attitude_error_max": self._att_max,
            "momentum_reduction": 1.0 - abs(last["L_z"]) / abs(Lz0) if Lz0 else float("nan"),
        }
        out.update(self.command_metrics())
        # Time after which every |s_i| stays below eps_i (None if never, or no sliding variables).
        out["sliding_settle_time_s"] = None
        if self._has_e:
            out["base_tracking_error_final"] = abs(self._e0_last)  # |theta_d - theta_b|, rad
        if self._has_s and self._settle is not None:
            out["sliding_settle_time_s"] = self._settle.result()
            out["sliding_max_abs"] = [float(v) for v in self._s_max]
        return out
