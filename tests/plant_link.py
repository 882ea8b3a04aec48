"""A pymavlink client of the plant's endpoint over real UDP, and a PlantServer serving on a free
instance: shared by the endpoint, parameter, telemetry, identity, stream and geo tests."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from pathlib import Path

from aerotool.mission.model import G_M_S2, default_mission_path, load_mission
from aerotool.sitl_plant.endpoint import PlantServer
from aerotool.wire import dialect, px4
from paper_loop import paper_loop

mav_mod = dialect.module()
BASE = paper_loop(load_mission(default_mission_path()))
HOVER_NORM = BASE.vehicle.mass_kg * G_M_S2 / BASE.vehicle.max_thrust_n
# the plant's period: its API link's ODOMETRY interval, PX4's ONBOARD default 30 Hz rounded to
# whole physics steps (33 ms) until a client asks for another (tests/sitl_plant/test_telemetry.py)
PERIOD_US = 33_000
REPO = Path(__file__).resolve().parents[1]


class Client:
    """A minimal MAVLink client: own UDP socket + parse_buffer (no mavutil)."""

    def __init__(self, port: int, plant_port: int, sysid=255, compid=190, signing_key=None):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.plant = ("127.0.0.1", plant_port)
        self.mav = mav_mod.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.pending = []
        self.sysid = 1                   # the plant's system id (serve: instance + 1, as PX4 SITL)
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = 3
            self.mav.signing.timestamp = 1

    def close(self):
        self.sock.close()

    def pack(self, msg) -> bytes:
        b = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return b

    def send(self, *msgs):
        self.sock.sendto(b"".join(self.pack(m) for m in msgs), self.plant)

    def send_raw(self, data: bytes):
        self.sock.sendto(data, self.plant)

    def datagram(self, timeout=1.0):
        """The messages of the next datagram (None on timeout), or what `until` left over."""
        if self.pending:
            out, self.pending = self.pending, []
            return out
        self.sock.settimeout(timeout)
        try:
            data, _ = self.sock.recvfrom(65535)
        except socket.timeout:
            return None
        return self.mav.parse_buffer(data) or []

    def until(self, pred, timeout=2.0):
        """Messages until one satisfies pred: (that message or None, all seen). The rest of the
        datagram that held it is kept for the next call."""
        seen = []
        end = time.monotonic() + timeout
        while True:
            while self.pending:
                m = self.pending.pop(0)
                seen.append(m)
                if pred(m):
                    return m, seen
            if time.monotonic() >= end:
                return None, seen
            self.pending = self.datagram(max(0.01, end - time.monotonic())) or []

    def drain(self, seconds):
        """Read (and keep up with) the stream for `seconds` of wall time."""
        self.until(lambda m: False, seconds)

    def command(self, cmd, *params, target=None, timeout=1.0):
        target = (self.sysid, 1) if target is None else target
        p = list(params) + [0.0] * (7 - len(params))
        self.send(mav_mod.MAVLink_command_long_message(target[0], target[1], cmd, 0, *p))
        ack, seen = self.until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                               timeout)
        return ack, seen

    def setpoint(self, time_boot_ms, rates=(0.0, 0.0, 0.0), thrust=HOVER_NORM, mask=128):
        return mav_mod.MAVLink_set_attitude_target_message(
            time_boot_ms, self.sysid, 1, mask, [1.0, 0.0, 0.0, 0.0], rates[0], rates[1], rates[2],
            thrust)


@contextlib.contextmanager
def serve(mission=BASE, lockstep=False, start=50, signing_key=None, recorder=None, **kw):
    n = px4.free_instance(start, start + 400, 7)
    srv = PlantServer(mission, instance=n, lockstep=lockstep, signing_key=signing_key,
                      recorder=recorder, **kw)
    client = Client(px4.CLIENT_API_PORT + n, px4.PLANT_API_PORT + n, signing_key=signing_key)
    client.sysid = srv.sysid
    th = threading.Thread(target=srv.run, daemon=True)
    th.start()
    try:
        yield srv, client, n
    finally:
        srv.stop()
        th.join(5.0)
        srv.close()
        client.close()
        assert not th.is_alive()
