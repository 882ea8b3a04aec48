"""The autopilot's estimate against /truth over the push, and what the tangential law sees of it.

    .venv/bin/python benchmarks/px4_tilt.py LOG.mcap [LOG.mcap ...]

For each log of an `aerotool fly --autopilot px4` run (the offboard logs the estimate it flew,
`/offboard/estimate`): over the force phase, the mean and RMS of the thrust direction's error
(body -z in NED of the estimate minus the truth's, mrad, N / E / D), of the velocity (mm/s) and of
the body rates (mrad/s); the tangential error per surface coordinate from /truth (q_l - q_d, mean
and RMS, mm, a plane surface: q = (east, up) of the tip for wall.toml); and the disturbance the
loop (13) saw, d = m e'' + b e' + k e from /truth (0.2 s smoothed, N, mean and RMS; with k_i > 0
its mean is what the integral holds, k_i int e). A tilt error
delta shows as a mean d of lambda delta along the slide and an offset d / k (docs/DEVNOTES.md,
issue 20: EKF2's tilt carries the accelerometer bias it cannot observe). Logs without
/offboard/estimate (replica runs) print the tangential part only. Body FRD, world NED.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def _thrust_dir(q):
    """-R(q) e3: the thrust direction in NED for quaternions wxyz (N x 4)."""
    w, x, y, z = q.T
    return -np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], 1)


def analyse(path: Path) -> dict:
    from aerotool.runlog.log import read_log

    st, tr, es = [], [], []
    for r in read_log(path, topics=["/offboard/status", "/truth", "/offboard/estimate"]):
        m = r.message
        if r.topic == "/offboard/status":
            if m["phase"] == "force" and m["q_d_m"][0] is not None:
                st.append((m["t_s"], *m["q_d_m"], m["thrust_n"]))
        elif r.topic == "/truth":
            tr.append((m["t_s"], *m["tool_tip_ned_m"], *m["quaternion_wxyz"],
                       *m["velocity_ned_m_s"], *m["body_rates_frd_rad_s"]))
        else:
            es.append((m["t_s"], *m["quaternion_wxyz"], *m["velocity_ned_m_s"],
                       *m["body_rates_frd_rad_s"]))
    if not st:
        return {"error": "no force phase in /offboard/status"}
    st, tr = np.array(st), np.array(tr)
    t0, t1 = st[0, 0], st[-1, 0]
    T = tr[(tr[:, 0] >= t0) & (tr[:, 0] <= t1)]
    qd = np.stack([np.interp(T[:, 0], st[:, 0], st[:, k]) for k in (1, 2)], 1)
    e = np.stack([T[:, 2], -T[:, 3]], 1) - qd          # plane wall.toml: q = (east, up)
    out = {"force_s": (float(t0), float(t1)),
           "e_mean_mm": (1e3 * e.mean(0)).round(2).tolist(),
           "e_rms_mm": (1e3 * np.sqrt((e ** 2).mean(0))).round(2).tolist()}
    from aerotool.review import load_run
    mis = load_run(path).mission                      # the log's own mission (its attachment)
    if mis is None:
        from aerotool.mission.model import default_mission_path, load_mission
        mis = load_mission(default_mission_path())
    m_kg, k, b = mis.vehicle.mass_kg, mis.controller.tangential_k, mis.controller.tangential_b
    dt = float(np.median(np.diff(T[:, 0])))
    n = max(1, int(0.2 / dt))
    ker = np.ones(n) / n
    d = []
    for j in range(2):
        es_ = np.convolve(e[:, j], ker, "same")
        ed = np.gradient(es_, dt)
        edd = np.gradient(np.convolve(ed, ker, "same"), dt)
        d.append((m_kg * edd + b * ed + k * e[:, j])[n:-n])
    d = np.array(d)
    out["gains"] = (m_kg, k, b)
    out["d_mean_n"] = d.mean(1).round(4).tolist()
    out["d_rms_n"] = np.sqrt((d ** 2).mean(1)).round(4).tolist()
    if es:
        E = np.array(es)
        E = E[(E[:, 0] >= t0) & (E[:, 0] <= t1)]
        Ti = np.stack([np.interp(E[:, 0], tr[:, 0], tr[:, c]) for c in range(tr.shape[1])], 1)
        qt = Ti[:, 4:8] / np.linalg.norm(Ti[:, 4:8], axis=1)[:, None]
        dz = _thrust_dir(E[:, 1:5]) - _thrust_dir(qt)
        dv = E[:, 5:8] - Ti[:, 8:11]
        dw = E[:, 8:11] - Ti[:, 11:14]
        out["tilt_mean_mrad"] = (1e3 * dz.mean(0)).round(3).tolist()
        out["tilt_rms_mrad"] = (1e3 * np.sqrt((dz ** 2).mean(0))).round(3).tolist()
        out["vel_mean_mm_s"] = (1e3 * dv.mean(0)).round(2).tolist()
        out["rate_rms_mrad_s"] = (1e3 * np.sqrt((dw ** 2).mean(0))).round(2).tolist()
        lam = float(np.mean(st[:, 3]))
        out["lambda_n"] = round(lam, 2)
        out["tilt_force_n"] = (lam * dz.mean(0)[:2]).round(4).tolist()   # N, E
    return out


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    for a in argv:
        p = Path(a)
        if not p.exists():
            print(f"px4_tilt: {p}: no such log", file=sys.stderr)
            return 2
        print(p.name, analyse(p))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
