"""Benchmark of the SITL plant: the plant core per control period, and the plant in lockstep.

    python benchmarks/bench_plant.py [--rounds 3] [--periods 5000] [--sim-s 10] [--no-pin]

1. Plant core (pure, no I/O): us per 4 ms control period (4 x 1 kHz RK4 physics steps, sensors,
   autopilot, rate loop) in Hold, in Offboard with setpoints, and with the tool pushing on the
   wall, with the kernels (sitl_plant.kernels) compiled (the default) or interpreted
   (AEROTOOL_NUMBA=0 for this run); the parts called one by one from Python (physics step,
   sensors, autopilot update, rate loop), and the bare period. Target: <= 60 us per period
   (docs/PERFORMANCE.md: plain-Python plant step 51 us, numba 1.9 us).
2. Lockstep RTF: `aerotool plant --lockstep` as its own process against a trivial client in this
   process (own UDP socket + the dialect's parse_buffer, no mavutil) that answers every bundle
   with a hover setpoint stamped with the bundle's time. Both processes pinned to one CPU
   (docs/PERFORMANCE.md rule 4) unless --no-pin. RTF = simulated s / wall s.

Medians of interleaved rounds; the numbers are printed, nothing is asserted.
"""

from __future__ import annotations

import argparse
import math
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from aerotool.mission.model import G_M_S2, default_mission_path, load_mission  # noqa: E402
from aerotool.wire import px4  # noqa: E402

HOVER_MISSION = """# bench_plant.py: the default mission (every key at its default), airborne in Hold
[mission]
name = "bench-hover"

[plant]
start = "hover"
start_position_ned_m = [0.0, 0.0, -1.5]
"""


def _hover_mission(x: float = 0.0):
    base = load_mission(default_mission_path())
    return base.replace("plant", start="hover", start_position_ned_m=(x, 0.0, -1.5))


def _median_us(fn, n: int, rounds: int) -> float:
    out = []
    for _ in range(rounds):
        t = time.perf_counter()
        fn(n)
        out.append((time.perf_counter() - t) / n * 1e6)
    return statistics.median(out)


def bench_core(periods: int, rounds: int) -> None:
    from aerotool.mission import jit
    from aerotool.sitl_plant import kernels as K
    from aerotool.sitl_plant.core import PlantCore

    m = _hover_mission()
    hover_norm = m.vehicle.mass_kg * G_M_S2 / m.vehicle.max_thrust_n
    if not jit.ENABLED:
        periods = max(periods // 20, 50)

    def hold(n):
        c = PlantCore(m)
        for _ in range(n):
            c.step()

    def offboard(n):
        c = PlantCore(m)
        for _ in range(300):
            c.setpoint(0.0, 0.0, 0.0, hover_norm)
            c.step()
        c.command(176, (1.0, 6.0, 0.0))
        assert c.autopilot.mode == "OFFBOARD"
        for _ in range(n):
            c.setpoint(0.0, 0.0, 0.0, hover_norm)
            c.step()

    contact_mission = _hover_mission(x=0.64)

    def contact(n):
        c = PlantCore(contact_mission)
        for _ in range(300):
            c.setpoint(0.0, 0.0, 0.0, hover_norm)
            c.step()
        c.command(176, (1.0, 6.0, 0.0))
        c.physics.external_force_ned_n[:] = [3.0, 0.0, 0.0]
        for _ in range(200):
            c.setpoint(0.0, 0.0, 0.0, hover_norm)
            c.step()
        assert c.physics.in_contact
        for _ in range(n):
            c.setpoint(0.0, 0.0, 0.0, hover_norm)
            c.step()

    results = {}
    for name, fn in (("hold", hold), ("offboard", offboard), ("contact", contact)):
        results[name] = _median_us(fn, periods, rounds)
    label = "compiled kernels" if jit.ENABLED else "interpreted kernels (AEROTOOL_NUMBA=0)"

    c = PlantCore(m)
    for _ in range(50):
        c.step()
    ph, se, ap = c.physics, c.sensors, c.autopilot
    n_sub = c.n_sub

    def bare(n):
        for _ in range(n):
            K.period(ph.S, ph.P, se.SN, se.SP, se.RNG, se.BUF, ap.R, ap.RP, ap.XT, ap.QT, ph.EV, 0,
                     n_sub, c.physics_rate_hz)

    pos, quat = list(ph.pos), list(ph.quat)

    def physics_only(n):
        ph.reset(pos, quat)
        for _ in range(n):
            ph.step(m.vehicle.mass_kg * G_M_S2, (0.0, 0.0, 0.0), c.dt_s)

    def sensors_only(n):
        for j in range(n):
            se.imu(ph)
            se.wrench(ph, j)

    est = c.estimate

    def update_only(n):
        for _ in range(n):
            ap.update(c.t_us, est)

    g, f = (0.01, -0.02, 0.005), (0.0, 0.0, 0.0)

    def rate_only(n):
        for j in range(n):
            ap.rate_torque(j & 3, g, f, f)

    parts = {
        "physics step (x%d)" % n_sub: _median_us(physics_only, periods * n_sub, rounds) * n_sub,
        "sensors imu+wrench (x%d)" % n_sub: _median_us(sensors_only, periods * n_sub,
                                                       rounds) * n_sub,
        "autopilot update (x1)": _median_us(update_only, periods, rounds),
        "rate loop (x%d)" % n_sub: _median_us(rate_only, periods * n_sub, rounds) * n_sub,
    }
    print(f"plant core, {label}, us per 4 ms control period (median of {rounds} rounds, "
          f"{periods} periods):")
    for k, v in results.items():
        print(f"  {k:<28} {v:8.1f}   (target <= 60)")
    print(f"  {'bare kernel period':<28} {_median_us(bare, periods, rounds):8.1f}   "
          f"(PERFORMANCE.md numba plant step: 1.9)")
    print("  parts called from Python, per period:")
    for k, v in parts.items():
        print(f"    {k:<26} {v:8.1f}")


def bench_lockstep(sim_s: float, pin: bool) -> dict:
    from aerotool.wire import dialect

    mod = dialect.module()
    n = px4.free_instance(150, 400, 13)
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as f:
        f.write(HOVER_MISSION)
        mission_path = f.name
    cpu = None
    if pin and hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", px4.CLIENT_API_PORT + n))
    sock.settimeout(20.0)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    pre = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
    plant = subprocess.Popen([sys.executable, "-m", "aerotool.cli", "plant", mission_path,
                              "--lockstep", "--quiet", "--instance", str(n)], cwd=REPO, env=env,
                             preexec_fn=pre)
    mav = mod.MAVLink(None, srcSystem=1, srcComponent=191)
    mav.robust_parsing = True
    m = load_mission(mission_path)
    hover = m.vehicle.mass_kg * G_M_S2 / m.vehicle.max_thrust_n
    period_us = 1_000_000 // m.plant.control_rate_hz
    target_steps = int(round(sim_s * 1e6 / period_us))
    steps = 0
    t_first = None
    t0_us = None
    last_us = -1
    try:
        while steps < target_steps:
            data, peer = sock.recvfrom(65535)
            odo = None
            for msg in mav.parse_buffer(data) or []:
                if msg.get_msgId() == 331:
                    odo = msg
            if odo is None or odo.time_usec == last_us:
                continue
            last_us = odo.time_usec
            if t_first is None:
                t_first, t0_us = time.perf_counter(), last_us
            sp = mod.MAVLink_set_attitude_target_message(
                last_us // 1000, 1, 1, 128, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, hover)
            b = sp.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            sock.sendto(b, peer)
            steps += 1
        wall = time.perf_counter() - t_first
        sim = (last_us - t0_us) * 1e-6
    finally:
        plant.terminate()
        plant.wait(10)
        sock.close()
        os.unlink(mission_path)
        if cpu is not None:
            os.sched_setaffinity(0, set(range(os.cpu_count() or 1)))
    return {"rtf": sim / wall, "us_per_step": wall / max(steps - 1, 1) * 1e6, "steps": steps,
            "pinned_cpu": cpu}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--periods", type=int, default=5000)
    ap.add_argument("--sim-s", type=float, default=10.0, help="simulated seconds per RTF run")
    ap.add_argument("--no-pin", action="store_true", help="do not pin the two processes")
    args = ap.parse_args()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs")
    bench_core(args.periods, args.rounds)
    runs = [bench_lockstep(args.sim_s, not args.no_pin) for _ in range(args.rounds)]
    rtf = statistics.median(r["rtf"] for r in runs)
    us = statistics.median(r["us_per_step"] for r in runs)
    where = "one CPU" if runs[0]["pinned_cpu"] is not None else "unpinned"
    print(f"lockstep plant + trivial client ({where}, {args.sim_s:g} s simulated, median of "
          f"{len(runs)}):")
    print(f"  RTF {rtf:8.1f}   ({us:.0f} us wall per 4 ms step, plant + client + 2 datagrams)")
    print("  per run: " + ", ".join(f"{r['rtf']:.1f}" for r in runs))
    if not math.isfinite(rtf):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
