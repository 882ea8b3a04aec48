"""Cost of the run log (PERFORMANCE.md rule 5): per-message write cost, file size, read and merge.

    python benchmarks/log_bench.py [--seconds 20]

Prints medians of three rounds. Compare with PERFORMANCE.md: "MCAP write of one small JSON
message (json.dumps dominates) 12-15 us".
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import synthlog  # noqa: E402

from wirelog.log import LogWriter, merge, read_log  # noqa: E402

TRUTH = {"t_s": 1.234, "position_ned_m": [0.123456789, -0.2345678, -1.0012345],
         "velocity_ned_m_s": [0.01, 0.02, -0.03], "quaternion_wxyz": [0.999, 0.01, 0.02, 0.03],
         "body_rates_frd_rad_s": [0.1, 0.2, 0.3], "tool_tip_ned_m": [0.9, 0.0, -1.3],
         "tool_tip_velocity_ned_m_s": [0.0, 0.1, 0.0], "contact_force_ned_n": [-6.01, 0.2, 0.01],
         "h_m": -0.002, "surface_normal_ned": [-1.0, 0.0, 0.0], "in_contact": True,
         "collision": False}
STATUS = {"t_s": 1.234, "phase": "force", "law": "force", "force_desired_n": 6.0,
          "force_normal_n": 6.013, "q_l_m": [0.1234, -0.0012], "q_d_m": [0.1240, 0.0],
          "nu": [0.01, -0.02, 0.0], "thrust_n": 15.2, "rates_sp_frd_rad_s": [0.01, -0.02, 0.0]}
ODOM = {"time_usec": 1234000, "frame_id": 1, "child_frame_id": 12, "x": 0.1, "y": 0.2,
        "z": -1.0, "q": [1.0, 0.0, 0.0, 0.0], "vx": 0.0, "vy": 0.0, "vz": 0.0, "rollspeed": 0.1,
        "pitchspeed": 0.2, "yawspeed": 0.0, "pose_covariance": [float("nan")] * 21,
        "velocity_covariance": [float("nan")] * 21, "reset_counter": 0, "estimator_type": 0,
        "quality": 100}


def _per_message_us(topic: str, msg: dict, n: int, folder: str) -> float:
    path = os.path.join(folder, "w.mcap")
    w = LogWriter(path)
    w.record(topic, 0, msg)
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        w.record(topic, k * 4_000_000, msg)
    dt = time.perf_counter() - t0
    w.close()
    return dt / n * 1e6


def _json_us(msg: dict, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        json.dumps(msg, separators=(",", ":"), allow_nan=False)
    return (time.perf_counter() - t0) / n * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=20000)
    args = ap.parse_args()
    n = args.messages
    with tempfile.TemporaryDirectory() as d:
        rows = []
        for name, topic, msg in (("/truth", "/truth", TRUTH), ("/offboard/status",
                                 "/offboard/status", STATUS),
                                 ("ODOMETRY (NaN covariances)", "/mavlink/out/ODOMETRY", ODOM)):
            w = statistics.median(_per_message_us(topic, msg, n, d) for _ in range(3))
            j = statistics.median(_json_us(TRUTH if topic == "/truth" else msg, n // 4)
                                  for _ in range(3)) if "NaN" not in name else float("nan")
            rows.append((name, w, j))
        print(f"{'message':<30} {'LogWriter.record us':>20} {'json.dumps alone us':>20}")
        for name, w, j in rows:
            print(f"{name:<30} {w:20.2f} " + (f"{j:20.2f}" if j == j else f"{'n/a (NaN)':>20}"))

        # a synthetic 25 s run (250 Hz truth + status + 50 Hz extras)
        t0 = time.perf_counter()
        exp = synthlog.write_run(os.path.join(d, "run.mcap"))
        t_write = time.perf_counter() - t0
        size = os.path.getsize(os.path.join(d, "run.mcap"))
        t0 = time.perf_counter()
        msgs = sum(1 for _ in read_log(os.path.join(d, "run.mcap")))
        t_read = time.perf_counter() - t0
        synthlog.write_run(os.path.join(d, "parts"), parts=True)
        t0 = time.perf_counter()
        res = merge([os.path.join(d, "parts", "plant.mcap"),
                     os.path.join(d, "parts", "offboard.mcap")], os.path.join(d, "m.mcap"))
        t_merge = time.perf_counter() - t0
        dur = exp["duration_s"]
        print(f"\nsynthetic run: {dur:g} s simulated, {msgs} messages, {size / 1e6:.2f} MB "
              f"({size / dur / 1e3:.0f} kB per simulated s, {size / msgs:.0f} B/message)")
        print(f"  generate + write  {t_write:6.2f} s  (includes the generator's own maths)")
        print(f"  read all          {t_read:6.2f} s  ({t_read / msgs * 1e6:.1f} us/message)")
        print(f"  merge two parts   {t_merge:6.2f} s  ({t_merge / res['messages'] * 1e6:.1f} "
              f"us/message)")
    print("\nPERFORMANCE.md reference: MCAP write of one small JSON message 12-15 us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
