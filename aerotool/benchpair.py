"""The floor `aerotool bench` compares `aerotool fly` with (issue 13): a bare two-process
pymavlink pair over UDP, compiled maths, no log (docs/PERFORMANCE.md, "numba maths, processes on one
vCPU, one datagram per direction").

    python -m aerotool.benchpair plant MISSION STEPS     (prints its UDP port, then its result)
    python -m aerotool.benchpair offboard PORT STEPS HOVER_FRACTION

`pair(mission_path, steps)` runs both (its docstring has each side); DEVNOTES "aerotool
bench's floor".
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time

__all__ = ["pair", "run_plant", "run_offboard"]

RECV_TIMEOUT_S = 10.0
HOVER_Z_NED_M = -1.0


def _pin() -> None:
    cpu = os.environ.get("AEROTOOL_PIN_CPU", "")
    if cpu.strip():
        try:
            os.sched_setaffinity(0, {int(cpu)})
        except (ValueError, AttributeError, OSError):
            pass


def _compile_hover():
    import numba

    @numba.njit(cache=True)
    def _hover(z, vz, qw, qx, qy, qz, wx, wy, wz, hover_frac):
        """Body-rate setpoint (FRD rad/s) and normalised thrust: hold z = HOVER_Z_NED_M level."""
        thrust = hover_frac * (1.0 + 0.8 * (z - HOVER_Z_NED_M) + 0.6 * vz)
        thrust = min(max(thrust, 0.0), 1.0)
        s = 1.0 if qw >= 0.0 else -1.0
        return (-6.0 * s * qx - 0.2 * wx, -6.0 * s * qy - 0.2 * wy, -2.0 * s * qz - 0.1 * wz,
                thrust)

    return _hover


def run_plant(mission_path: str, steps: int) -> dict:
    import numpy as np

    from aerotool.mission.model import load_mission
    from aerotool.sitl_plant import kernels as K
    from aerotool.sitl_plant.core import PlantCore
    from aerotool.wire import dialect

    D = dialect.module()
    from aerotool.sitl_plant.endpoint.streams import odometry_steps

    mission = load_mission(mission_path)
    core = PlantCore(mission)
    pl = mission.plant      # fly's period: the ODOMETRY interval the offboard asks for
    core.set_period_steps(odometry_steps(1e6 / mission.controller.telemetry_rate_hz,
                                         pl.physics_rate_hz, pl.ekf_rate_hz))
    ph, se, ap = core.physics, core.sensors, core.autopilot
    S, P, EV, SN, SP, RNG, BUF = core.tables()
    R, RP = ap.R, ap.RP
    period, n_sub, rate = K.period, core.n_sub, core.physics_rate_hz
    params = ph.params
    thrust_max = params.max_thrust_n
    R[0].armed = True
    wd0, thrust_cmd = R["wd0"][0], R["thrust_cmd"]   # the rate loop's held setpoint (views)
    mav = D.MAVLink(None, srcSystem=1, srcComponent=1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(RECV_TIMEOUT_S)
    print(sock.getsockname()[1], params.mass_kg * params.g_m_s2 / thrust_max, flush=True)
    _pin()
    _hello, peer = sock.recvfrom(65536)
    nan21 = [float("nan")] * 21
    sn = SN.view(np.float64)          # the SENSED row as floats: the estimate's 13 from e0
    e0 = K.SENSED.offset("est_pos_ned_m")
    assert K.SENSED.offset("est_rate_frd_rad_s") == e0 + 10
    period_us = core.control_period_us
    clock = time.thread_time_ns
    parts = {"core": 0, "encode": 0, "decode": 0, "socket": 0}
    j = 0
    t_wall0 = time.perf_counter()
    last = clock()
    for k in range(steps):
        period(S, P, SN, SP, RNG, BUF, R, RP, ap.XT, ap.QT, EV, j, n_sub, rate)   # events not read
        j += n_sub
        e = sn[e0:e0 + 13].tolist()
        now = clock()
        parts["core"] += now - last
        last = now
        raw = mav.odometry_encode((k + 1) * period_us, 1, 12, e[0], e[1], e[2], e[6:10], e[3],
                                  e[4], e[5], e[10], e[11], e[12], nan21, nan21, 0, 0,
                                  100).pack(mav)
        now = clock()
        parts["encode"] += now - last
        last = now
        sock.sendto(raw, peer)
        data = sock.recv(65536)
        now = clock()
        parts["socket"] += now - last
        last = now
        msgs = mav.parse_buffer(data)
        sp = msgs[0]
        now = clock()
        parts["decode"] += now - last
        last = now
        wd0[0] = sp.body_roll_rate
        wd0[1] = sp.body_pitch_rate
        wd0[2] = sp.body_yaw_rate
        thrust_cmd[0] = sp.thrust * thrust_max
    wall = time.perf_counter() - t_wall0
    parts["core"] += clock() - last
    sock.sendto(b"", peer)                               # done: the offboard reports
    off = json.loads(sock.recv(65536))
    sim = steps * period_us * 1e-6
    return {"steps": steps, "simulated_s": sim, "wall_s": wall, "rtf": sim / wall,
            "us_per_step": wall / steps * 1e6,
            "parts_us": {"plant": {k: v / steps / 1000.0 for k, v in parts.items()},
                         "offboard": off},
            "final_z_ned_m": ph.pos[2]}


def run_offboard(port: int, steps: int, hover_frac: float) -> None:
    from aerotool.wire import dialect

    D = dialect.module()
    hover = _compile_hover()
    hover(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5)        # compile before the loop
    mav = D.MAVLink(None, srcSystem=255, srcComponent=190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(RECV_TIMEOUT_S)
    _pin()
    plant = ("127.0.0.1", port)
    sock.sendto(b"hello", plant)
    q0 = [1.0, 0.0, 0.0, 0.0]
    clock = time.thread_time_ns
    parts = {"core": 0, "encode": 0, "decode": 0, "socket": 0}
    last = clock()
    while True:
        data = sock.recv(65536)
        now = clock()
        parts["socket"] += now - last
        last = now
        if not data:
            break
        od = mav.parse_buffer(data)[0]
        now = clock()
        parts["decode"] += now - last
        last = now
        q = od.q
        wx, wy, wz, th = hover(od.z, od.vz, q[0], q[1], q[2], q[3], od.rollspeed, od.pitchspeed,
                               od.yawspeed, hover_frac)
        now = clock()
        parts["core"] += now - last
        last = now
        raw = mav.set_attitude_target_encode(od.time_usec // 1000, 1, 1, 0b10000000, q0, wx, wy,
                                             wz, th).pack(mav)
        now = clock()
        parts["encode"] += now - last
        last = now
        sock.sendto(raw, plant)
    sock.sendto(json.dumps({k: v / steps / 1000.0 for k, v in parts.items()}).encode(), plant)


def pair(mission_path, steps: int, timeout_s: float = 300.0) -> dict:
    """Run the pair once (two subprocesses, pinned like fly's lockstep pair); the plant's result
    dict (below). RuntimeError (one line) when a side fails.

    Plant: `sitl_plant.core.PlantCore(mission)` builds and compiles the arrays; its period is fly's
    (the ODOMETRY interval `[controller] telemetry_rate_hz` asks for: 10 physics steps at 100 Hz by
    default, as `sitl_plant.endpoint` sets it), and every step is one `sitl_plant.kernels.period`
    (the compiled control period: rate loop, 1 kHz RK4 physics, sensors, estimate) on them, then one
    ODOMETRY (pymavlink's `odometry_encode(...).pack`) from the estimate, sent as one datagram, and
    a blocking wait for the answer. Offboard: receive, parse with the dialect's `parse_buffer`, a
    trivial compiled controller (`_hover`: altitude and attitude PD in NED / FRD, no mission logic),
    one SET_ATTITUDE_TARGET back. Lockstep, one datagram each way per step, both processes pinned to
    the same CPU, own sockets, no log, no autopilot modes.

    The plant prints one JSON line: simulated s, wall s, RTF and thread CPU us per step split into
    core (the period kernel + writing the setpoint), encode, decode and socket; the offboard's own
    split arrives in a final datagram (its JSON) after the last setpoint.
    """
    import subprocess

    env = dict(os.environ)
    env.pop("AEROTOOL_STATS", None)
    env.pop("AEROTOOL_PROFILE", None)
    try:
        env["AEROTOOL_PIN_CPU"] = str(min(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        pass
    cmd = [sys.executable, "-m", "aerotool.benchpair"]
    plant = subprocess.Popen(cmd + ["plant", str(mission_path), str(int(steps))], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    off = None
    try:
        first = plant.stdout.readline().split()
        if len(first) != 2:
            plant.kill()
            raise RuntimeError(f"the pair's plant did not start: {plant.stderr.read()[-300:]}")
        off = subprocess.Popen(cmd + ["offboard", first[0], str(int(steps)), first[1]], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        out, err = plant.communicate(timeout=timeout_s)
        off.wait(timeout=timeout_s)
        if plant.returncode != 0 or off.returncode != 0:
            raise RuntimeError(f"the pair failed (plant exit {plant.returncode}, offboard "
                               f"{off.returncode}): {(err or off.stderr.read())[-300:]}")
        return json.loads(out.strip().splitlines()[-1])
    finally:
        for p in (plant, off):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()


def main(argv: list[str]) -> int:
    if len(argv) == 3 and argv[0] == "plant":
        print(json.dumps(run_plant(argv[1], int(argv[2]))), flush=True)
        return 0
    if len(argv) == 4 and argv[0] == "offboard":
        run_offboard(int(argv[1]), int(argv[2]), float(argv[3]))
        return 0
    print("usage: python -m aerotool.benchpair plant MISSION STEPS | offboard PORT STEPS",
          file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
