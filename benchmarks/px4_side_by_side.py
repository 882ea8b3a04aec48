"""The ground probe of issue 21, side by side: `aerotool plant` and, when AEROTOOL_PX4 points at
a PX4 SITL build (a px4_sitl_default folder with bin/px4 and etc/), PX4's own SIH quadrotor.

    python benchmarks/px4_side_by_side.py [--seconds 6]

Each autopilot is started headless on its own instance; the probe listens on its offboard port
(14540 + N) with pymavlink and reports: the HEARTBEAT (system id, base / custom mode), the message
types and their rates at default, ODOMETRY asked for at 250 Hz, AUTOPILOT_VERSION's
capabilities, REQUEST_PROTOCOL_VERSION's ack, DO_SET_MODE Offboard and arming while disarmed
without setpoints (acks and texts). Prints one markdown table. Not the flight script (the 10 deg
step, the rate pulse, offboard loss): not written yet.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from pymavlink import mavutil

REPO = Path(__file__).resolve().parents[1]


def _start_plant(n: int):
    return subprocess.Popen([sys.executable, "-m", "aerotool.cli", "plant", "--instance", str(n),
                             "--quiet"], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def _start_px4(build: Path, n: int):
    work = Path(tempfile.mkdtemp(prefix="px4-side-"))
    env = dict(os.environ, PX4_SYS_AUTOSTART="10040")            # SIH quadrotor X
    log = open(work / "console.log", "w")
    return subprocess.Popen([str(build / "bin" / "px4"), "-d", "-i", str(n), "-w", str(work),
                             str(build / "etc")], cwd=work, env=env, stdout=log,
                            stderr=subprocess.STDOUT)


def probe(port: int, seconds: float) -> dict:
    m = mavutil.mavlink_connection(f"udpin:0.0.0.0:{port}", source_system=255,
                                   source_component=190)
    hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=60)
    if hb is None:
        raise SystemExit(f"no HEARTBEAT on UDP {port} within 60 s")
    sysid = hb.get_srcSystem()
    out = {"sysid": sysid, "base_mode": hb.base_mode, "custom_mode": hb.custom_mode}
    end = time.monotonic() + 2.0                     # past the boot, reading all of it
    while time.monotonic() < end:
        m.recv_match(blocking=True, timeout=0.1)
    while m.recv_match(blocking=False) is not None:   # nothing buffered from before
        pass
    counts: dict[str, int] = {}
    texts: list[str] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        x = m.recv_match(blocking=True, timeout=0.5)
        if x is None or x.get_srcSystem() != sysid:
            continue
        counts[x.get_type()] = counts.get(x.get_type(), 0) + 1
    out["rates"] = {k: v / seconds for k, v in sorted(counts.items())}

    def ack(cmd, *p, want=None, wait=3.0):
        p = list(p) + [0.0] * (7 - len(p))
        m.mav.command_long_send(sysid, 1, cmd, 0, *p)
        got, end = None, time.monotonic() + wait
        while time.monotonic() < end:
            x = m.recv_match(blocking=True, timeout=0.5)
            if x is None:
                continue
            if x.get_type() == "STATUSTEXT":
                texts.append(x.text)
            if x.get_type() == "COMMAND_ACK" and x.command == cmd and got is None:
                got = x.result
            if want and x.get_type() == want:
                out[want] = x
            if got is not None and (not want or want in out):
                break
        return got

    out["odometry_250_ack"] = ack(511, 331.0, 4000.0)
    stamps, end = [], time.monotonic() + 2.0
    while time.monotonic() < end:
        x = m.recv_match(type="ODOMETRY", blocking=True, timeout=0.5)
        if x is not None:
            stamps.append(x.time_usec)
    out["odometry_250_hz"] = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-6) \
        if len(stamps) > 2 else 0.0
    out["av_ack"] = ack(512, 148.0, want="AUTOPILOT_VERSION")
    av = out.get("AUTOPILOT_VERSION")
    out["capabilities"] = av.capabilities if av else None
    out["protocol_ack"] = ack(519)
    out["offboard_disarmed_ack"] = ack(176, 1.0, 6.0)          # custom main mode 6: Offboard
    out["arm_ack"] = ack(400, 1.0)
    out["texts"] = texts[-4:]
    m.close()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=6.0)
    args = ap.parse_args()
    runs = {}
    n = 11
    proc = _start_plant(n)
    try:
        runs["plant"] = probe(14540 + n, args.seconds)
    finally:
        proc.terminate()
        proc.wait(20)
    build = os.environ.get("AEROTOOL_PX4")
    if build and (Path(build) / "bin" / "px4").exists():
        n = 9        # PX4's rc offsets the ports by the instance only up to 9
        proc = _start_px4(Path(build), n)
        try:
            runs["PX4 SIH"] = probe(14540 + n, args.seconds)
        finally:
            proc.terminate()
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
    else:
        print("AEROTOOL_PX4 not set (or no bin/px4 there): the plant only", file=sys.stderr)
    names = list(runs)
    rows = [("system id", lambda r: r["sysid"]), ("base / custom mode",
            lambda r: f"{r['base_mode']} / {r['custom_mode']:#x}"),
            ("message types at default", lambda r: len(r["rates"])),
            ("ODOMETRY asked 250 Hz: ack, Hz", lambda r: f"{r['odometry_250_ack']}, "
                                                          f"{r['odometry_250_hz']:.0f}"),
            ("AUTOPILOT_VERSION capabilities", lambda r: r["capabilities"]),
            ("REQUEST_PROTOCOL_VERSION ack", lambda r: r["protocol_ack"]),
            ("DO_SET_MODE Offboard (disarmed, no setpoints) ack",
             lambda r: r["offboard_disarmed_ack"]),
            ("then arm ack", lambda r: r["arm_ack"]),
            ("last texts", lambda r: "; ".join(r["texts"]))]
    print("| | " + " | ".join(names) + " |")
    print("|---|" + "---|" * len(names))
    for label, f in rows:
        print(f"| {label} | " + " | ".join(str(f(runs[k])) for k in names) + " |")
    kinds = sorted(set().union(*(r["rates"] for r in runs.values())))
    for k in kinds:
        print(f"| {k} Hz | " + " | ".join(f"{runs[r]['rates'].get(k, 0):.1f}" for r in names)
              + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
