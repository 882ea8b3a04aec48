"""A scripted stand-in for PX4's side of the simulator link (SimulatorMavlink, TCP client), for
the tests of `aerotool plant --autopilot px4` in CI, where no PX4 build exists.

It does what PX4's simulator_mavlink does on the wire: connects to TCP 4560 + instance, sends a
HEARTBEAT and COMMAND_LONG SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 us), reads what the
simulator sends and answers HIL_SENSOR (id 0) with HIL_ACTUATOR_CONTROLS (flags bit 0 =
lockstep) from a script: `controls(t_us) -> (armed, (x0, x1, x2, x3))`, starting after
`boot_sensors` HIL_SENSOR messages (PX4 publishes outputs only once its modules run).
"""

from __future__ import annotations

import select
import socket
import time

from aerotool.wire import dialect

MODE_ARMED = 128 | 1        # MAV_MODE_FLAG_SAFETY_ARMED | custom (PX4's mode_flag_custom)


class StandIn:
    def __init__(self, port: int, *, lockstep: bool = True, boot_sensors: int = 3,
                 connect_timeout_s: float = 30.0):
        self.mod = dialect.module()
        self.mav = self.mod.MAVLink(None, srcSystem=1, srcComponent=1)
        self.mav.robust_parsing = True
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=1.0)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.lockstep = lockstep
        self.boot_sensors = boot_sensors
        self.received: list = []          # every message from the simulator, in order
        self.sensors_seen = 0
        self.controls_sent = 0
        self._send(self.mod.MAVLink_heartbeat_message(2, 12, 0, 0, 0, 3))
        self._send(self.mod.MAVLink_command_long_message(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0))

    def _send(self, msg) -> None:
        self.sock.sendall(msg.pack(self.mav))

    def close(self) -> None:
        self.sock.close()

    def read(self, timeout_s: float = 0.2) -> list:
        """Messages that arrived within timeout_s (wall), appended to `received` too."""
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        if not r:
            return []
        data = self.sock.recv(65536)
        if not data:
            raise ConnectionError("the simulator closed the connection")
        msgs = [m for m in (self.mav.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
        self.received.extend(msgs)
        return msgs

    def answer(self, t_us: int, armed: bool, x) -> None:
        controls = list(x) + [0.0] * (16 - len(x))
        self._send(self.mod.MAVLink_hil_actuator_controls_message(
            t_us, controls, MODE_ARMED if armed else 1, 1 if self.lockstep else 0))
        self.controls_sent += 1

    def fly(self, controls, until_t_us: int, timeout_s: float = 60.0) -> None:
        """Answer every HIL_SENSOR with controls(t_us) until one at or after until_t_us."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in self.read(0.5):
                if m.get_type() == "HIL_SENSOR" and m.id == 0:
                    self.sensors_seen += 1
                    if self.sensors_seen > self.boot_sensors:
                        armed, x = controls(m.time_usec)
                        self.answer(m.time_usec, armed, x)
                    if m.time_usec >= until_t_us:
                        return
        raise TimeoutError(f"no HIL_SENSOR at t >= {until_t_us} us within {timeout_s} s")

    def of_type(self, name: str) -> list:
        return [m for m in self.received if m.get_type() == name]
