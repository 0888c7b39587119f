"""Summary metrics of a tethered-space-robot capture run (issue 5, docs/model/tsr.md), from the
records in batches (tsrsim.analysis.summary): target motion, tension, grasp time, the
convergence of xi = (l, alpha, psi), contacts and the capture outcome."""
from __future__ import annotations

import math

import numpy as np

from tsrsim.analysis.summary import Metrics, SettleTime
from tsrsim.errors import LogError

_STATE, _TARGET, _COMMAND, _CTRL = "/tsr/state", "/tsr/target", "/tsr/command", "/controller/state"
_CONTACT, _CAPTURE = "/tsr/contact", "/tsr/capture"

#: the places of the closing fingers a and b (docs/model/tsr.md): their first touch starts the grasp
GRASP_PLACES = ("a0a1", "a1a2", "b0b1", "b1b2")
#: convergence bands of (l, alpha, psi): m, rad, rad (the chapter's, section 9.3)
BANDS = (0.01, math.radians(0.01), math.radians(0.01))
STEADY_WINDOW_S = 5.0  # the length's steady error: mean |e_l| over the last 5 s


class TSRMetrics(Metrics):
    topics = (_STATE, _TARGET, _COMMAND, _CTRL, _CONTACT, _CAPTURE)
    units = {"contact_count": "", "contact_count_after_20s": ""}  # (counts; the other names end in their unit)

    def __init__(self, metadata):
        super().__init__(metadata)
        self._t = None  # first and last /tsr/state time
        self._target0 = None  # r_O[0], psi_t[0]
        self._dx = self._disp = 0.0
        self._yaw_last = None
        self._T = None  # min, max tension
        self._grasp = None
        self._contact_ns = None  # the latest contact record's time (ns): the grasp is known up to it
        self._ctrl_seen = self._has_e = False
        self._pending = []  # controller (t_ns, t, e) not yet classified before/after the grasp
        self._settle = [SettleTime(b) for b in BANDS]
        self._settle_pre = [SettleTime(b) for b in BANDS]
        self._pre_last = None  # e at the last controller step before the grasp
        self._s0 = None
        self._past = -math.inf
        self._tail = []  # (t, |e_l|) batches that may be in the last STEADY_WINDOW_S
        self._e_last = None
        self._places = None  # contact places
        self._con = None
        self._capture = None

    # -------------------------------------------------------------- feeding
    def update(self, batches):
        super().update(batches)
        s = batches.get(_STATE)
        if s is not None and len(s):
            t = s["t"]
            self._t = [float(t[0]) if self._t is None else self._t[0], float(t[-1])]
        tg = batches.get(_TARGET)
        if tg is not None and len(tg):
            r, yaw = tg["r_O"], tg["psi_t"]
            if self._target0 is None:
                self._target0 = (r[0].copy(), float(yaw[0]))
            r0 = self._target0[0]
            self._dx = max(self._dx, float(np.max(np.abs(r[:, 0] - r0[0]))))
            self._disp = max(self._disp, float(np.max(np.linalg.norm(r - r0, axis=1))))
            self._yaw_last = float(yaw[-1])
        cmd = batches.get(_COMMAND)
        if cmd is not None and len(cmd):
            T = cmd["T"]
            lo, hi = float(np.min(T)), float(np.max(T))
            self._T = (lo, hi) if self._T is None else (min(self._T[0], lo), max(self._T[1], hi))
        con = batches.get(_CONTACT)
        if con is not None and len(con):
            self._contact(con)
        c = batches.get(_CTRL)
        if c is not None and len(c):
            if not self._ctrl_seen:
                self._ctrl_seen, self._has_e = True, "e" in c.cols
            if self._has_e:
                self._pending.append((c.t_ns.copy(), c["t"].copy(), np.array(c["e"], dtype=float)))
                self._controller(final=False)
        cap = batches.get(_CAPTURE)
        if cap is not None and len(cap):
            self._capture = (bool(cap["captured"][-1]),
                             bool(cap["caged"][-1]) if "caged" in cap.cols else False,
                             str(cap["detail"][-1]) if "detail" in cap.cols else "")

    def _contact(self, c) -> None:
        t = c["t"]
        if self._grasp is None:
            grasp = [c[f"active.{p}"].astype(bool) for p in GRASP_PLACES if f"active.{p}" in c.cols]
            if grasp:
                hit = np.flatnonzero(np.any(grasp, axis=0))
                if hit.size:
                    self._grasp = float(t[hit[0]])
        self._contact_ns = int(c.t_ns[-1])
        if self._places is None:
            self._places = c.names("F_N")
            n = len(self._places)
            self._con = {"prev": np.zeros(n, dtype=bool), "first": True, "counts": np.zeros(n, dtype=np.int64),
                         "after20": np.zeros(n, dtype=np.int64), "peak": np.zeros(n), "sq": 0.0, "k": 0,
                         "impulse": 0.0, "carry": None}
        st = self._con
        F = np.stack([c[f"F_N.{n}"] for n in self._places], axis=1)  # (k, places, 3)
        mag = np.linalg.norm(F[:, :, :2], axis=2)
        active = mag > 0.0
        prev = np.vstack([st["prev"][None, :], active[:-1]])
        onsets = active & ~prev  # a contact = an onset (inactive -> active) of a place; the first record counts
        st["counts"] += onsets.sum(axis=0)
        late = t >= 20.0
        if st["first"]:
            late[0] = False  # (the first record is no onset after 20 s)
            st["first"] = False
        st["after20"] += onsets[late].sum(axis=0)
        st["prev"] = active[-1].copy()
        np.maximum(st["peak"], mag.max(axis=0), out=st["peak"])
        total = np.linalg.norm(F[:, :, :2].sum(axis=1), axis=1)
        st["sq"] += float(np.sum(total**2))
        st["k"] += len(t)
        ms = mag.sum(axis=1)
        if st["carry"] is not None:  # the previous batch's last record lasts until this one's first
            st["impulse"] += st["carry"][1] * (float(t[0]) - st["carry"][0])
        st["impulse"] += float(np.sum(ms[:-1] * np.diff(t)))
        st["carry"] = (float(t[-1]), float(ms[-1]))

    def _controller(self, final: bool) -> None:
        """Classify the pending controller records up to the latest contact record's time (the
        grasp is known there), or all of them (``final``)."""
        while self._pending:
            t_ns, t, e = self._pending[0]
            if final or self._contact_ns is None and sum(len(p[0]) for p in self._pending) > 100_000:
                n = len(t_ns)
            else:
                if self._contact_ns is None:
                    return
                n = int(np.searchsorted(t_ns, self._contact_ns, side="right"))
            if n == 0:
                return
            self._rows(t[:n], e[:n])
            if n == len(t_ns):
                self._pending.pop(0)
            else:
                self._pending[0] = (t_ns[n:], t[n:], e[n:])
                return

    def _rows(self, t, e) -> None:
        for i, s in enumerate(self._settle):
            s.update(t, e[:, i])
        pre = t < self._grasp if self._grasp is not None else np.ones(t.shape, dtype=bool)
        if pre.any():
            for i, s in enumerate(self._settle_pre):
                s.update(t[pre], e[pre, i])
            self._pre_last = e[np.flatnonzero(pre)[-1]].copy()
        e_a = -e[:, 1]  # alpha - alpha_d
        if self._s0 is None:
            self._s0 = float(np.sign(e_a[0])) if e_a[0] != 0 else 1.0
        self._past = max(self._past, float(np.max(-self._s0 * e_a)))
        self._tail.append((t.copy(), np.abs(e[:, 0])))
        while len(self._tail) > 1 and self._tail[0][0][-1] < t[-1] - STEADY_WINDOW_S:
            self._tail.pop(0)
        self._e_last = e[-1].copy()

    # -------------------------------------------------------------- result
    def result(self):
        if self._t is None:
            raise LogError(f"no messages on '{_STATE}'; not a complete tsrsim log of this system")
        if self._target0 is None:
            raise LogError(f"no messages on '{_TARGET}'; not a complete tsrsim log of this system")
        self._controller(final=True)
        out = {
            "duration_s": self._t[1] - self._t[0],
            "target_yaw_final_deg": math.degrees(self._yaw_last - self._target0[1]),
            "target_max_dx_m": self._dx,
            "target_max_displacement_m": self._disp,
        }
        if self._T is not None:
            out["tension_min_N"], out["tension_max_N"] = self._T
        out["grasp_time_s"] = self._grasp
        if self._has_e and self._e_last is not None:
            # (l, alpha, psi) errors xi_d - xi
            out["length_settle_time_s"], out["alpha_settle_time_s"], out["psi_settle_time_s"] = (
                s.result() for s in self._settle)
            if self._settle_pre[0].t0 is not None:  # the same, on the approach only (up to the first touch)
                (out["length_settle_before_grasp_s"], out["alpha_settle_before_grasp_s"],
                 out["psi_settle_before_grasp_s"]) = (s.result() for s in self._settle_pre)
                if self._grasp is not None:
                    out["psi_error_at_grasp_deg"] = float(np.degrees(self._pre_last[2]))
                    out["length_error_at_grasp_m"] = float(self._pre_last[0])
            # Overshoot: the largest excursion of alpha past its reference, opposite to the initial error.
            out["alpha_overshoot_deg"] = float(-self._s0 * np.degrees(max(0.0, self._past)))
            tc = np.concatenate([b[0] for b in self._tail])
            el = np.concatenate([b[1] for b in self._tail])
            out["length_steady_error_m"] = float(np.mean(el[tc >= tc[-1] - STEADY_WINDOW_S]))
            out["alpha_error_final_deg"] = float(np.degrees(self._e_last[1]))
            out["psi_error_final_deg"] = float(np.degrees(self._e_last[2]))
        else:
            out.update(length_settle_time_s=None, alpha_settle_time_s=None, psi_settle_time_s=None)
        st = self._con
        if st is not None:
            names = self._places
            out["contact_count"] = {n: int(c) for n, c in zip(names, st["counts"])}
            out["contact_count_after_20s"] = {n: int(c) for n, c in zip(names, st["after20"])}
            out["impact_force_peak_N"] = float(st["peak"].max()) if st["peak"].size else 0.0
            out["impact_force_peak_by_place_N"] = {n: float(v) for n, v in zip(names, st["peak"])}
            out["force_rms_N"] = math.sqrt(st["sq"] / st["k"])
            out["impulse_total_Ns"] = st["impulse"]
        if self._capture is not None:
            out["captured"], out["caged"], out["capture_detail"] = self._capture
        return out
