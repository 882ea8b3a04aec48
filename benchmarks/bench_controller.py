"""Cost of one offboard controller step (`OffboardCore.step`), plain Python floats.

Flies the default mission (or the one given) once on the tests' ideal plant to record the samples,
then replays them through a fresh core several times and prints microseconds per step by phase
(median / mean / p99 of the best round), plus the per-call cost of the pure parts of a hybrid
step; first the same with the compiled steady steps (OffboardCore(accel=True)). Target: <= ~20 us
per step (docs/PERFORMANCE.md: controller step plain Python ~10 us, numba ~2 us).

    python benchmarks/bench_controller.py [MISSION] [--rounds 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from aerotool.mission.model import default_mission_path, load_mission  # noqa: E402
from aerotool.offboard import control as C  # noqa: E402
from aerotool.offboard.core import OffboardCore  # noqa: E402

from ideal_plant import IdealPlant, fly  # noqa: E402


def record(mission):
    core = OffboardCore(mission)
    plant = IdealPlant(mission, force_noise_n=0.05)
    samples = []
    fly(core, plant, mission.run.max_duration_s, on_step=lambda s, o, p: samples.append(s))
    return samples


def replay(mission, samples, accel=False):
    core = OffboardCore(mission, accel=accel)
    per = {}
    pc = time.perf_counter_ns
    t_all = pc()
    for s in samples:
        t0 = pc()
        o = core.step(s)
        dt = pc() - t0
        per.setdefault(o.status["phase"], []).append(dt)
    return per, (pc() - t_all) / len(samples) / 1000.0


def bench_calls(mission, n=20000):
    surf = __import__("aerotool.mission.surfaces", fromlist=["make_surface"]).make_surface(mission.surface)
    d = mission.tool.tip_offset_frd_m
    d1, d3, al = C.sigma_consts(d)
    R = C.quat_to_rot((0.97, 0.02, -0.2, 0.05))
    w, y, yd = (0.1, -0.3, 0.05), (0.99, 0.1, -1.2), (0.0, 0.1, -0.02)
    dec = surf.decompose(y, yd, 1.5)
    u_d = (5.0, 0.3, -14.0)
    cases = {
        "quat_to_rot": lambda: C.quat_to_rot((0.97, 0.02, -0.2, 0.05)),
        "tip_state": lambda: C.tip_state((0.6, 0.1, -1.0), (0.0, 0.1, 0.0), R, w, d),
        f"{surf.kind}.decompose": lambda: surf.decompose(y, yd, 1.5),
        "tangential_u_l (13)": lambda: C.tangential_u_l(dec, (0.1, 1.2), (0.0, 0.0), (0.0, 0.0),
                                                        (0.1, 0.0), 1.5, 4.0, 4.0),
        "force_u_h (15)": lambda: C.force_u_h(dec, 6.0, 0.2, 8.0),
        "decode (17)": lambda: C.decode(R, w, u_d, d1, d3, al, 1.5, 9.81),
        "nu3dot_yaw": lambda: C.nu3dot_yaw(R, w, (0.1, 0.2, 0.0), 0.5, -0.2, 0.0, d1, d3, al,
                                           10.0, 2.0, 3.0),
        "free_flight": lambda: C.free_flight((0, 0, -1), (0, 0, 0), R, (0.1, 0, -1), (0, 0, 0),
                                             (0, 0, 0), 0.0, 1.5, 9.81, 3.0, 3.0, 8.0),
    }
    out = {}
    for name, f in cases.items():
        best = min(_time(f, n) for _ in range(3))
        out[name] = best
    return out


def _time(f, n):
    t0 = time.perf_counter_ns()
    for _ in range(n):
        f()
    return (time.perf_counter_ns() - t0) / n / 1000.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission", nargs="?", default=str(default_mission_path()))
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args(argv)
    m = load_mission(a.mission)
    samples = record(m)
    print(f"mission {m.meta.name}: {len(samples)} samples "
          f"({len(samples) / m.plant.control_rate_hz:.1f} s simulated)")
    replay(m, samples[:400], accel=True)            # compile / load the kernel
    fast = [replay(m, samples, accel=True) for _ in range(a.rounds)]
    best = min(fast, key=lambda r: r[1])
    print(f"OffboardCore(accel=True).step (compiled steady steps, offboard.kernels), best of "
          f"{a.rounds}: mean {best[1]:.1f} us over all steps; by phase (median us): "
          + ", ".join(f"{ph} {statistics.median(v) / 1000.0:.1f}" for ph, v in best[0].items()))
    rounds = [replay(m, samples) for _ in range(a.rounds)]
    best_i = min(range(len(rounds)), key=lambda i: rounds[i][1])
    per, mean_all = rounds[best_i]
    print(f"OffboardCore.step (plain-Python reference), best of {a.rounds} rounds: mean "
          f"{mean_all:.1f} us over all steps")
    print(f"{'phase':<10} {'steps':>6} {'median us':>10} {'mean us':>8} {'p99 us':>8}")
    for ph, v in per.items():
        v = sorted(x / 1000.0 for x in v)
        p99 = v[min(len(v) - 1, int(0.99 * len(v)))]
        print(f"{ph:<10} {len(v):>6} {statistics.median(v):>10.1f} {statistics.fmean(v):>8.1f} "
              f"{p99:>8.1f}")
    print("pure parts, us per call:")
    for name, us in bench_calls(m).items():
        print(f"  {name:<22} {us:6.2f}")
    hybrid = [x / 1000.0 for ph in ("approach", "force", "retreat") for x in per.get(ph, [])]
    if hybrid:
        med = statistics.median(hybrid)
        print(f"hybrid step median {med:.1f} us (target <= 20 us): "
              f"{'ok' if med <= 20.0 else 'over'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
