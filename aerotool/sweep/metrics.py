"""A run's sweep metrics, computed while it flies (no records kept).

`RunMetrics` is the accumulator `fly_in_process(..., metrics=...)` feeds; `result(stats)` gives
review's definitions (docs/DEVNOTES.md "What review's numbers mean") in constant memory. Each
metric and how the steady window is rebuilt: docs/DEVNOTES.md "Sweeps". Pure numpy.
"""

from __future__ import annotations

import math

import numpy as np

METRIC_NAMES = ("force_rms_pct", "true_force_rms_pct", "tangential_rms_mm", "max_tilt_deg",
                "max_nu_rad_s", "max_rate_rad_s", "sat_roll_share", "sat_pitch_share",
                "sat_yaw_share", "sat_thrust_share", "t_end_s")
SAT_AXES = ("roll", "pitch", "yaw", "thrust")      # sitl_plant.kernels.SAT_AXES
STEADY_TOLERANCE = 1e-6                            # review: f_d >= f_d_final * (1 - 1e-6)


def _fin(x):
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _nanmax(a) -> float:
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else -math.inf


class RunMetrics:
    """The streaming accumulator of one run (module doc). kind, radius_m: the mission's surface
    (the tangential error of a sphere or cylinder is measured along it)."""

    def __init__(self, kind: str = "plane", radius_m: float = 1.0):
        self.kind, self.radius = kind, float(radius_m)
        self.max_tilt = self.max_nu = self.max_rate = -math.inf
        self.tang_n, self.tang_sse = 0, 0.0
        self.fd_max = -math.inf
        self.t_last = None                 # the last sample's time, s
        self._reset_force()
        self._pending: list = []

    def _reset_force(self) -> None:
        self.n, self.sse = 0, 0.0          # steady samples, sum of (f_h - f_d)^2
        self.t0 = None
        self.c = 0.0                       # shift of the truth sums (f_d at the reset)
        self.tr = [0, 0.0, 0.0]            # truth window committed: n, sum(x - c), sum((x - c)^2)
        self.tp = [0, 0.0, 0.0]            # truth after the last steady sample (pending)

    # ---- feeding
    def rows(self, rows, phase: str) -> None:
        """A fused segment: rows of aerotool.inprocess.fastloop's ROW record, all in `phase`."""
        self._flush()
        tr, st = rows["truth"], rows["status"]
        self._feed(rows["t_us"] * 1e-6,
                   tr["quaternion_wxyz"], tr["body_rates_frd_rad_s"],
                   tr["contact_force_ned_n"], tr["surface_normal_ned"],
                   st["force_desired_n"], st["force_normal_n"], st["q_l_m"], st["q_d_m"],
                   st["nu"], np.full(len(rows), phase == "force"))

    def step(self, truth: dict, status: dict) -> None:
        """One step of the Python loop: its /truth record and the controller's status."""
        self._pending.append((truth["t_s"], *truth["quaternion_wxyz"],
                              *truth["body_rates_frd_rad_s"], *truth["contact_force_ned_n"],
                              *truth["surface_normal_ned"], status["force_desired_n"],
                              status["force_normal_n"], *status["q_l_m"], *status["q_d_m"],
                              *status["nu"], 1.0 if status["phase"] == "force" else 0.0))

    def _flush(self) -> None:
        if not self._pending:
            return
        a = np.array(self._pending, dtype=float)
        self._pending = []
        self._feed(a[:, 0], a[:, 1:5], a[:, 5:8], a[:, 8:11], a[:, 11:14], a[:, 14], a[:, 15],
                   a[:, 16:18], a[:, 18:20], a[:, 20:23], a[:, 23] != 0.0)

    def _feed(self, t, quat, omega, fe, nrm, fd, fh, ql, qd, nu, force) -> None:
        if not len(t):
            return
        self.t_last = float(t[-1])
        # attitude and nu: every sample
        w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
        r33 = (w * w - x * x - y * y + z * z) / (w * w + x * x + y * y + z * z)
        self.max_tilt = max(self.max_tilt, _nanmax(np.degrees(np.arccos(np.clip(r33, -1, 1)))))
        self.max_rate = max(self.max_rate, _nanmax(np.sqrt(np.sum(omega * omega, axis=1))))
        self.max_nu = max(self.max_nu, _nanmax(np.sqrt(np.sum(nu * nu, axis=1))))
        if not force.any():
            if self.t0 is not None:
                self._add(self.tp, fe, nrm, slice(None))
            return
        # tangential error over the force phase
        from aerotool.review.metrics import tangential_error_m

        e = tangential_error_m(ql[force], qd[force], self.kind, self.radius)
        e = e[np.isfinite(e)]
        self.tang_n += int(e.size)
        self.tang_sse += float(np.sum(e * e))
        # the steady force window
        m = _nanmax(fd[force])
        if m > self.fd_max:
            if self.fd_max < m * (1.0 - STEADY_TOLERANCE):
                self._reset_force()
                self.c = m
            self.fd_max = m
        if self.fd_max == -math.inf:
            if self.t0 is not None:
                self._add(self.tp, fe, nrm, slice(None))
            return
        steady = force & np.isfinite(fd) & np.isfinite(fh)
        steady &= fd >= self.fd_max * (1.0 - STEADY_TOLERANCE)
        idx = np.flatnonzero(steady)
        if not idx.size:
            if self.t0 is not None:
                self._add(self.tp, fe, nrm, slice(None))
            return
        err = fh[idx] - fd[idx]
        self.n += int(idx.size)
        self.sse += float(np.sum(err * err))
        i0, i1 = int(idx[0]), int(idx[-1])
        if self.t0 is None:
            self.t0 = float(t[i0])
            self._add(self.tr, fe, nrm, slice(i0, i1 + 1))
        else:
            for k in range(3):
                self.tr[k] += self.tp[k]
            self._add(self.tr, fe, nrm, slice(0, i1 + 1))
        self.tp = [0, 0.0, 0.0]
        self._add(self.tp, fe, nrm, slice(i1 + 1, None))

    def _add(self, acc, fe, nrm, sl) -> None:
        """Sums of the true normal force n . F_contact (shifted by c) over the rows sl."""
        xs = np.sum(fe[sl] * nrm[sl], axis=1)
        xs = xs[np.isfinite(xs)] - self.c
        acc[0] += int(xs.size)
        acc[1] += float(np.sum(xs))
        acc[2] += float(np.sum(xs * xs))

    # ---- the numbers
    def result(self, stats: dict | None = None) -> dict:
        """The metrics (METRIC_NAMES; None where undefined). stats: fly_in_process's, with the
        physics steps and saturated steps it holds when run with metrics."""
        self._flush()
        out = dict.fromkeys(METRIC_NAMES)
        out["max_tilt_deg"] = _fin(self.max_tilt)
        out["max_rate_rad_s"] = _fin(self.max_rate)
        out["max_nu_rad_s"] = _fin(self.max_nu)
        out["t_end_s"] = self.t_last
        if self.tang_n:
            out["tangential_rms_mm"] = 1e3 * math.sqrt(self.tang_sse / self.tang_n)
        f = self.fd_max
        if self.n and f:
            out["force_rms_pct"] = _fin(100.0 * math.sqrt(self.sse / self.n) / abs(f))
            n, s1, s2 = self.tr
            if n:
                d = f - self.c                       # sum((x - f)^2) from the shifted sums
                mse = max(0.0, (s2 - 2.0 * d * s1 + n * d * d) / n)
                out["true_force_rms_pct"] = _fin(100.0 * math.sqrt(mse) / abs(f))
        steps = (stats or {}).get("physics_steps")
        if steps:
            for a in SAT_AXES:
                out[f"sat_{a}_share"] = stats.get(f"saturated_steps_{a}", 0) / steps
        return out
