"""Benchmark of the plant's physics and sensors (pure core): microseconds per 1 ms physics step and
per 4 ms control period (4 physics steps + IMU + estimate + 4 force-sensor samples), in free
flight, pushing the tool against the default wall (sliding), and sitting on the ground.

Run: python benchmarks/bench_physics.py [--seconds S] [--rounds N] [--profile SCENARIO]
Target (task brief): whole plant core <= 60 us per 4 ms period; physics ~<= 10 us per step.
"""

from __future__ import annotations

import argparse
import statistics
import time

from aerotool.mission.model import G_M_S2, Mission
from aerotool.sitl_plant.physics import Physics
from aerotool.sitl_plant.sensors import Sensors


def _setup(kind: str):
    m = Mission()
    phys = Physics(m)
    sens = Sensors(m)
    mg = m.vehicle.mass_kg * G_M_S2
    if kind == "free flight":
        phys.reset((0.0, 0.0, -2.0), (1.0, 0.0, 0.0, 0.0), vel=(0.3, -0.2, 0.0),
                   omega=(0.01, -0.02, 0.05))
        thrust, push = mg, (0.0, 0.0, 0.0)
    elif kind == "wall contact":
        # tip (0.35 ahead of the CoM) just touching the wall x = 1, pushed with 6 N and sliding
        phys.reset((1.0 - 0.35 - 0.002, 0.0, -1.3), (1.0, 0.0, 0.0, 0.0), vel=(0.0, 0.2, 0.0))
        thrust, push = mg, (6.0, 1.5, 0.0)
    elif kind == "on ground":
        phys.reset((0.0, 0.0, phys.ground_rest_z_m), (1.0, 0.0, 0.0, 0.0))
        thrust, push = 0.0, (0.0, 0.0, 0.0)
    else:
        raise ValueError(kind)
    phys.external_force_ned_n = list(push)
    return m, phys, sens, thrust


def _torque(phys):
    """Once per control period: cancel tau_c and hold the attitude level (PD), body FRD N m."""
    tau = phys.contact_torque_frd_nm
    q, w = phys.quat, phys.omega
    s = 1.0 if q[0] >= 0.0 else -1.0
    return tuple(-tau[i] - 2.0 * s * q[i + 1] - 0.3 * w[i] for i in range(3))


def run(kind: str, seconds: float):
    m, phys, sens, thrust = _setup(kind)
    dt = 1.0 / m.plant.physics_rate_hz
    per = m.plant.physics_rate_hz // m.plant.control_rate_hz
    periods = int(seconds * m.plant.control_rate_hz)
    step = phys.step
    # physics only
    substeps = 0
    t0 = time.perf_counter()
    for _ in range(periods):
        cmd = _torque(phys)
        for _ in range(per):
            step(thrust, cmd, dt)
            substeps += phys.substeps
    t_phys = time.perf_counter() - t0
    # physics + sensors, as the plant core samples them
    _, phys, sens, thrust = _setup(kind)
    step = phys.step
    imu, est, wr = sens.imu, sens.estimate, sens.wrench
    t_us = 0
    dt_us = int(round(dt * 1e6))
    t0 = time.perf_counter()
    for _ in range(periods):
        cmd = _torque(phys)
        for _ in range(per):
            step(thrust, cmd, dt)
            t_us += dt_us
            wr(phys, t_us)
        imu(phys)
        est(phys)
    t_all = time.perf_counter() - t0
    n_steps = periods * per
    return {
        "us_per_step": t_phys / n_steps * 1e6,
        "us_per_period_physics": t_phys / periods * 1e6,
        "us_per_period_with_sensors": t_all / periods * 1e6,
        "substeps_per_step": substeps / n_steps,
        "in_contact": phys.in_contact, "on_ground": phys.on_ground,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per round")
    ap.add_argument("--rounds", type=int, default=3, help="rounds (median reported)")
    ap.add_argument("--profile", choices=("free flight", "wall contact", "on ground"),
                    help="also print a cProfile of one scenario (slower: profiler overhead)")
    a = ap.parse_args(argv)
    kinds = ("free flight", "wall contact", "on ground")
    results = {k: [] for k in kinds}
    for _ in range(a.rounds):          # interleaved rounds
        for k in kinds:
            results[k].append(run(k, a.seconds))
    print(f"medians of {a.rounds} interleaved rounds (best round in brackets)")
    print(f"{'scenario':14s} {'us/step':>15s} {'us/4ms phys':>12s} {'us/4ms +sens':>13s} "
          f"{'substeps':>9s}  state")
    for k in kinds:
        rs = results[k]
        med = {f: statistics.median(r[f] for r in rs)
               for f in ("us_per_step", "us_per_period_physics", "us_per_period_with_sensors",
                         "substeps_per_step")}
        best = min(r["us_per_step"] for r in rs)
        last = rs[-1]
        state = ("in contact" if last["in_contact"] else "") + \
            (" on ground" if last["on_ground"] else "")
        print(f"{k:14s} {med['us_per_step']:7.2f} ({best:5.2f}) "
              f"{med['us_per_period_physics']:12.1f} "
              f"{med['us_per_period_with_sensors']:13.1f} {med['substeps_per_step']:9.2f}  "
              f"{state.strip() or 'free'}")
    if a.profile:
        import cProfile
        import pstats
        prof = cProfile.Profile()
        prof.runcall(run, a.profile, a.seconds)
        print(f"\nprofile of {a.profile!r} (tottime, s):")
        pstats.Stats(prof).sort_stats("tottime").print_stats(8)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
