"""A test double for the `bin/px4` of a PX4 SITL build: NOT PX4, it only plays the few outward
signs `aerotool fly --autopilot px4` watches (tests/aerotool/test_fly_px4.py writes a fake build folder
whose bin/px4 runs this file).

Modes (argv[1]; the rest is what fly passes PX4: -d -i N -w DIR ETC):
- `exit`:  exit 3 at once (a PX4 that cannot start);
- `hang`:  sleep forever, never connect, never send anything (a PX4 that hangs at boot);
- `crash`: connect to the simulator port (TCP 4560 + N), send a HEARTBEAT (sysid N + 1,
  autopilot PX4) and a HOME_POSITION to UDP 14540 + N every 0.1 s, then exit 139 after
  `AEROTOOL_STUB_CRASH_S` seconds (default 4) of wall time (a PX4 crashing in flight).
Every mode first writes its pid to <DIR>/stub.pid, so a test can check it is gone.
"""

from __future__ import annotations

import os
import socket
import sys
import time


def main() -> int:
    mode = sys.argv[1]
    args = sys.argv[2:]
    n = int(args[args.index("-i") + 1])
    workdir = args[args.index("-w") + 1]
    with open(os.path.join(workdir, "stub.pid"), "w") as f:
        f.write(str(os.getpid()))
    if mode == "exit":
        print("px4 stub: exiting with 3", flush=True)
        return 3
    if mode == "hang":
        while True:
            time.sleep(1.0)
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    from aerotool.wire import dialect

    mod = dialect.module()
    mav = mod.MAVLink(None, srcSystem=n + 1, srcComponent=1)
    tcp = None
    for _ in range(200):
        try:
            tcp = socket.create_connection(("127.0.0.1", 4560 + n), timeout=1.0)
            break
        except OSError:
            time.sleep(0.05)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    end = time.monotonic() + float(os.environ.get("AEROTOOL_STUB_CRASH_S", "4"))
    while time.monotonic() < end:
        hb = mod.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav)
        home = mod.MAVLink_home_position_message(
            473977420, 85455940, 488000, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0
        ).pack(mav)
        try:
            udp.sendto(hb + home, ("127.0.0.1", 14540 + n))
        except OSError:
            pass
        if tcp is not None:
            try:
                tcp.setblocking(False)
                tcp.recv(65536)          # drain what the plant sends
            except (BlockingIOError, OSError):
                pass
        time.sleep(0.1)
    print("px4 stub: crashing (exit 139)", flush=True)
    return 139


if __name__ == "__main__":
    raise SystemExit(main())
