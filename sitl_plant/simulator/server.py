"""`SimulatorServer`: the plant as the simulator PX4's simulator_mavlink module talks to (the
shell: sockets, clocks, the loop, the log; the arithmetic is in the pure sibling modules).

PX4 (SimulatorMavlink::run) connects as a TCP client to 4560 + instance and sends a HEARTBEAT
and a COMMAND_LONG SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION; it sets its clock from each
HIL_SENSOR's time_usec (id 0) and answers with HIL_ACTUATOR_CONTROLS once its outputs are
published (flags bit 0: built with its lockstep scheduler; time_usec its clock, i.e. the
HIL_SENSOR it answers). Like Gazebo Classic's mavlink_interface, the plant runs free (paced on
the wall clock, real time x speed) until the first HIL_ACTUATOR_CONTROLS; from then on in
lockstep it advances exactly one IMU period per HIL_ACTUATOR_CONTROLS answering its latest
HIL_SENSOR and sends the next one, waiting at most `[simulator] reply_timeout_s` of wall time
for each (an answer to an older HIL_SENSOR, in flight when lockstep began, sets the commands and
steps nothing). In real time it keeps the wall-clock pace and flies the
latest commands. PX4 silent (no connection within connect_timeout_s, no first
HIL_ACTUATOR_CONTROLS within it, no answer within reply_timeout_s, no HIL_ACTUATOR_CONTROLS for
reply_timeout_sim_s of simulated time, the connection closed): `PX4Silent` with one line.
The F/T sensor stays its own MAVLink device (UDP 15580 + i -> 15540 + i, compid 158), never
through PX4. docs/px4.md "The plant as PX4's simulator" is the contract.
"""

from __future__ import annotations

import math
import select
import socket
import time
from collections import deque


from aerotool.mission.airframe import rotors_of
from aerotool.wire import px4
from aerotool.wire.fastlink import Codec, plain_dict

from .. import kernels as K
from ..physics import Physics
from ..px4 import rotor_torque_bound_nm
from ..sensors import Sensors
from ..watchdog import check as watchdog_check, run_limit_us
from . import fields as FL
from .motors import motor_wrench
from .noise import SensorNoise
from .world import World, accel_ned_m_s2

__all__ = ["SimulatorServer", "PX4Silent", "BindError"]

SELECT_MAX_S = 0.1          # the loop notices stop() within this (wall)
REALTIME_MAX_LAG_S = 0.25   # free run: further behind than this, re-anchor instead of bursting
MAV_CMD_SET_MESSAGE_INTERVAL = 511
HIL_STATE_QUATERNION_ID = 115
MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE = 0, 8, 4


class PX4Silent(RuntimeError):
    """PX4 stopped answering (or never did): str() is the one line for the user (exit 1)."""


class BindError(OSError):
    """A port of the instance is taken (exit 75, like the replica's ports)."""


class SimulatorServer:
    """`SimulatorServer(mission, ...).run()`: serve one PX4 SITL instance until `stop()`, the
    watchdog, or PX4 falls silent (`PX4Silent`).

    Args: instance (TCP 4560 + instance, F/T sensor UDP 15580 + instance -> 15540 + instance),
    lockstep (else real time), speed (wall pace of the free run and of real time), seed (noise;
    default [sensors] seed), recorder (runlog.log.LogWriter or anything with record / event;
    None = no log), host (bind address). `counters`: traffic and protocol counts; `steps`:
    IMU periods simulated; `lockstep_steps`: of those, the ones answering a lockstep
    HIL_ACTUATOR_CONTROLS.
    """

    def __init__(self, mission, *, instance: int = 0, lockstep: bool = True, speed: float = 1.0,
                 seed: int | None = None, recorder=None, host: str = "127.0.0.1"):
        from aerotool.wire import dialect

        self.mission = mission
        self.mod = dialect.module()
        sim = mission.simulator
        self.sim = sim
        self.instance = int(instance)
        self.lockstep = bool(lockstep)
        self.speed = float(speed)
        self.recorder = recorder
        self.seed = int(mission.sensors.seed if seed is None else seed)
        self.phys = Physics(mission)
        # the rotors bound the torque (as with PX4's allocation in the replica), whatever
        # [plant] rate_controller the mission names for the replica
        bound = rotor_torque_bound_nm(mission)
        self.phys.params.max_torque_nm[:] = [b * (1.0 + 1e-9) for b in bound]
        self.sensors = Sensors(mission, seed=self.seed)          # the F/T sensor (kernels)
        self.noise = SensorNoise(sim, self.seed)
        self.world = World(mission)
        self.rotors = rotors_of(mission.vehicle)
        self.curve_a = float(mission.vehicle.motor_thrust_curve)
        p = mission.plant
        self.physics_rate_hz = p.physics_rate_hz
        self.n_sub = p.physics_rate_hz // sim.imu_rate_hz
        self.dt_s = 1.0 / p.physics_rate_hz
        self.period_us = 1_000_000 // sim.imu_rate_hz
        self.period_s = self.period_us * 1e-6
        self.every = {"mag": sim.imu_rate_hz // sim.mag_rate_hz,
                      "baro": sim.imu_rate_hz // sim.baro_rate_hz,
                      "gps": sim.imu_rate_hz // sim.gps_rate_hz,
                      "state": sim.imu_rate_hz // sim.state_rate_hz,
                      "heartbeat": sim.imu_rate_hz,
                      "mocap": sim.imu_rate_hz // sim.mocap_rate_hz if sim.mocap_rate_hz
                      else 0}
        ft = mission.sensors.force_sensor_rate_hz
        self.every["wrench"] = max(1, int(round(sim.imu_rate_hz / ft))) if ft > 0 else 1
        self.t_us = 0
        self.k = 0                      # IMU periods simulated
        self.j = 0                      # physics steps
        self.commands = (0.0,) * len(self.rotors)
        self.armed = False
        self.queue: deque = deque()     # lockstep: received HIL_ACTUATOR_CONTROLS not yet stepped
        self.lockstep_on = False        # lockstep has begun (first lockstep HIL_ACTUATOR_CONTROLS)
        self.got_controls = False
        self.last_controls_t_us = 0
        self.steps = 0
        self.lockstep_steps = 0
        self.watchdog = None
        self._silent_since: float | None = None    # wall time since PX4 owes an answer
        self._run_limit_us = run_limit_us(mission)
        self._stop = False
        self._mag = (0.0, 0.0, 0.0)
        self._pressure_pa = self.world.pressure_pa(self.phys.pos)
        self._temperature_c = self.world.temperature_c(self.phys.pos)
        self._W = K.truth_table()
        self.counters = {"packets_in": 0, "packets_out": 0, "bytes_in": 0, "garbage": 0,
                         "hil_actuator_controls": 0, "other_in": 0, "steps": 0,
                         "lockstep_steps": 0, "stale_controls": 0, "lockstep_resyncs": 0,
                         "ft_datagrams_out": 0}
        sysid = px4.px4_sitl_sysid(self.instance)
        self.codec = Codec(self.mod)
        self._specs: dict = {}
        self._topics: dict = {}
        self.mav = self.mod.MAVLink(None, srcSystem=sysid, srcComponent=px4.PLANT_COMPID)
        self.mav.robust_parsing = True
        self.ft_mav = self.mod.MAVLink(None, srcSystem=sysid, srcComponent=px4.FT_SENSOR_COMPID)
        self.conn: socket.socket | None = None
        self.ft_sock: socket.socket | None = None
        self.port = px4.SIMULATOR_TCP_PORT + self.instance
        self.host = host
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((host, self.port))
            self.listener.listen(1)
        except OSError as e:
            self.listener.close()
            raise BindError(f"cannot listen on TCP {host}:{self.port} (PX4's simulator port): "
                            f"{e.strerror}; is another plant running? try --instance") from None
        if mission.sensors.force_sensor:
            self.ft_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                self.ft_sock.bind((host, px4.FT_SENSOR_PORT + self.instance))
            except OSError as e:
                self.close()
                raise BindError(f"cannot bind UDP {host}:{px4.FT_SENSOR_PORT + self.instance} "
                                f"(F/T sensor device): {e.strerror}; try --instance") from None
            self.ft_sock.setblocking(False)
            self.ft_remote = ("127.0.0.1", px4.FT_CLIENT_PORT + self.instance)
        # offboard_sync: the offboard's answered ODOMETRY stamps (TIMESYNC on the F/T link)
        self.ob_last_us: int | None = None
        self.ob_diffs: list[int] = []
        self.ob_period_us = 0
        self.ob_misses = 0
        self.counters["offboard_syncs"] = 0
        self.counters["offboard_sync_waits"] = 0
        self.counters["offboard_sync_timeouts"] = 0
        self._record_truth()

    # ------------------------------------------------------------------ lifecycle
    def stop(self) -> None:
        """Ask the loop to end (signal handlers; thread-safe enough: one flag)."""
        self._stop = True

    def close(self) -> None:
        for s in (self.conn, self.listener, self.ft_sock):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass
        self.conn = None

    def _event(self, level: str, name: str, text: str) -> None:
        if self.recorder is not None:
            self.recorder.event(self.t_us * 1000, level, name, text)

    def _closed(self, how: str):
        return self._silent(f"PX4 closed the simulator connection (TCP {self.port}){how} at "
                            f"t = {self.t_us * 1e-6:.3f} s")

    def _silent(self, text: str):
        """Log the reason and raise PX4Silent with it."""
        self._event("error", "px4_silent", text)
        return PX4Silent(text)

    # ------------------------------------------------------------------ the loop
    def run(self) -> None:
        """Serve until stop() or the watchdog (returns), or PX4 falls silent (PX4Silent)."""
        start = time.monotonic()
        self._accept(start)
        if self._stop:
            return
        anchor_wall, anchor_t = time.monotonic(), self.t_us
        first_deadline = start + self.sim.connect_timeout_s
        while not self._stop:
            if self.lockstep_on:
                if not self.queue:
                    self._await_controls()
                    if self._stop:
                        break
                if not self.lockstep_on:          # PX4 went on without lockstep: free run
                    anchor_wall, anchor_t = time.monotonic(), self.t_us
                    continue
                if self.queue:
                    mid, args = self.queue.popleft()
                    self._apply(args)
                    self.lockstep_steps += 1
                    self._silent_since = None
                else:                             # PX4 skipped a cycle: step without it
                    self._resync()
                self._offboard_sync()
                self._advance()
            else:
                due = anchor_wall + (self.t_us + self.period_us - anchor_t) * 1e-6 / self.speed
                now = time.monotonic()
                if now - due > REALTIME_MAX_LAG_S:        # far behind: re-anchor, no burst
                    anchor_wall, anchor_t = now, self.t_us
                    due = now
                self._poll(max(0.0, due - now), until=due)
                if self._stop:
                    break
                if self.lockstep_on:
                    continue
                while self.queue:                          # the latest commands fly
                    self._apply(self.queue.popleft()[1])
                if not self.got_controls and time.monotonic() > first_deadline:
                    raise self._silent(
                        f"PX4 connected to TCP {self.host}:{self.port} but sent no "
                        f"HIL_ACTUATOR_CONTROLS within {self.sim.connect_timeout_s:g} s (wall): "
                        f"is it a SITL build running simulator_mavlink, airframe with motors "
                        f"on PWM_MAIN_FUNC1..4?")
                if self.got_controls and (self.t_us - self.last_controls_t_us
                                          > self.sim.reply_timeout_sim_s * 1e6):
                    raise self._silent(
                        f"PX4 sent no HIL_ACTUATOR_CONTROLS for "
                        f"{self.sim.reply_timeout_sim_s:g} s of simulated time (last at t = "
                        f"{self.last_controls_t_us * 1e-6:.3f} s, now {self.t_us * 1e-6:.3f} s)")
                self._advance()
            if self.watchdog is not None:
                break

    def _accept(self, start: float) -> None:
        deadline = start + self.sim.connect_timeout_s
        while not self._stop:
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise self._silent(
                    f"PX4 did not connect to TCP {self.host}:{self.port} within "
                    f"{self.sim.connect_timeout_s:g} s (wall): start PX4 SITL instance "
                    f"{self.instance} (simulator_mavlink connects to 4560 + instance)")
            r, _, _ = select.select([self.listener], [], [], min(SELECT_MAX_S, left))
            if r:
                conn, addr = self.listener.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                conn.settimeout(self.sim.reply_timeout_s)    # a send PX4 never reads: silent
                self.conn = conn
                self._event("info", "px4_connected",
                            f"PX4 connected to the simulator port TCP {self.port} from "
                            f"{addr[0]}:{addr[1]}")
                return

    def _await_controls(self) -> None:
        """Lockstep: wait for the next HIL_ACTUATOR_CONTROLS, at most lockstep_resync_s of wall
        time (then the loop steps without it), and PX4 silent (PX4Silent) once there has been
        no answer for reply_timeout_s of wall time."""
        now = time.monotonic()
        if self._silent_since is None:
            self._silent_since = now
        deadline = min(now + self.sim.lockstep_resync_s,
                       self._silent_since + self.sim.reply_timeout_s)
        while not self.queue and self.lockstep_on and not self._stop:
            now = time.monotonic()
            if now - self._silent_since >= self.sim.reply_timeout_s:
                raise self._silent(
                    f"PX4 did not answer HIL_SENSOR t = {self.t_us * 1e-6:.3f} s with "
                    f"HIL_ACTUATOR_CONTROLS within {self.sim.reply_timeout_s:g} s (wall, "
                    f"lockstep): PX4 stopped or hangs")
            if now >= deadline:
                return
            self._poll(min(SELECT_MAX_S, deadline - now))

    def _drain_offboard(self) -> None:
        """The offboard's sync reports on the F/T socket (non-blocking): TIMESYNC tc1 = 0,
        ts1 = the answered ODOMETRY stamp in ns."""
        while True:
            try:
                data, _ = self.ft_sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, OSError):
                return
            try:
                msgs = self.ft_mav.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - bad bytes are no report
                msgs = []
            for m in msgs:
                if m.get_type() != "TIMESYNC" or m.tc1 != 0:
                    continue
                t = int(m.ts1 // 1000)
                self.counters["offboard_syncs"] += 1
                self.ob_misses = 0
                if self.ob_last_us is not None and t > self.ob_last_us:
                    self.ob_diffs.append(t - self.ob_last_us)
                    del self.ob_diffs[:-8]
                    self.ob_period_us = min(self.ob_diffs)
                if self.ob_last_us is None or t > self.ob_last_us:
                    self.ob_last_us = t

    def _offboard_sync(self) -> None:
        """Lockstep with the offboard too ([simulator] offboard_sync): before PX4's clock moves
        to the next IMU period, the ODOMETRY the offboard is due to have answered (the next
        stamp after its last answer, at the period of its answers, once PX4's clock is one
        ODOMETRY period and one IMU period past it) must be answered, or offboard_sync_timeout_s of wall time passes (then
        PX4 goes on; after three misses in a row the plant stops waiting until the next
        report: the offboard has gone)."""
        if not self.sim.offboard_sync or self.ft_sock is None:
            return
        self._drain_offboard()
        if self.ob_last_us is None or self.ob_period_us <= 0 or self.ob_misses >= 3:
            return
        t_next = self.t_us + self.period_us
        # PX4's mavlink thread sends the ODOMETRY of stamp s within one stream interval of its
        # clock passing s (the stream's own schedule): the clock may run that far past the due
        # stamp, one IMU period more, before it waits (else it would wait for a message PX4
        # sends only when its clock moves)
        hold = 2 * self.ob_period_us + self.period_us
        if self.ob_last_us + hold >= t_next:
            return
        self.counters["offboard_sync_waits"] += 1
        deadline = time.monotonic() + self.sim.offboard_sync_timeout_s
        while self.ob_last_us + hold < t_next:
            left = deadline - time.monotonic()
            if left <= 0.0 or self._stop:
                self.ob_misses += 1
                self.counters["offboard_sync_timeouts"] += 1
                return
            r, _, _ = select.select([self.ft_sock], [], [], min(SELECT_MAX_S, left))
            if r:
                self._drain_offboard()

    def _resync(self) -> None:
        """No answer within lockstep_resync_s: one step at the held commands, so PX4's clock
        moves on (an answer that comes later is stale: it sets the commands, steps nothing)."""
        self.counters["lockstep_resyncs"] += 1
        n = self.counters["lockstep_resyncs"]
        if n <= 3 or n % 100 == 0:
            self._event("warning", "lockstep_resync",
                        f"PX4 did not answer HIL_SENSOR t = {self.t_us * 1e-6:.3f} s within "
                        f"{self.sim.lockstep_resync_s:g} s (wall): stepping without it "
                        f"(resync {n})")

    def _poll(self, wait_s: float, until: float | None = None) -> None:
        """Read what PX4 sent within wait_s (wall); with `until`, keep reading until then."""
        while True:
            r, _, _ = select.select([self.conn], [], [], max(0.0, min(SELECT_MAX_S, wait_s)))
            if r:
                try:
                    data = self.conn.recv(65536)
                except ConnectionError:             # reset: PX4 exited or crashed
                    raise self._closed(" (reset)") from None
                except (socket.timeout, OSError) as e:
                    raise self._silent(f"PX4's simulator connection failed at t = "
                                       f"{self.t_us * 1e-6:.3f} s: {e}") from None
                if not data:
                    raise self._closed("")
                self._receive(data)
                if self.lockstep_on and self.queue:
                    return
            if until is None or self._stop:
                return
            wait_s = until - time.monotonic()
            if wait_s <= 0.0:
                return

    # ------------------------------------------------------------------ receiving
    def _receive(self, data: bytes) -> None:
        self.counters["bytes_in"] += len(data)
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:            # robust_parsing: bad bytes are skipped, never fatal
            self.counters["garbage"] += 1
            msgs = []
        for msg in msgs:
            name = msg.get_type()
            if name == "BAD_DATA":
                self.counters["garbage"] += 1
                continue
            self.counters["packets_in"] += 1
            if self.recorder is not None:
                self.recorder.record(f"/mavlink/in/{name}", self.t_us * 1000, plain_dict(msg))
            if name == "HIL_ACTUATOR_CONTROLS":
                self._on_controls(msg)
            elif name == "COMMAND_LONG":
                self._on_command(msg)
            else:
                self.counters["other_in"] += 1

    def _on_controls(self, msg) -> None:
        self.counters["hil_actuator_controls"] += 1
        if self._silent_since is not None:     # PX4 is alive: its silence starts again
            self._silent_since = time.monotonic()
        armed, lockstep, x = FL.actuator_command(msg.controls, msg.mode, msg.flags,
                                                 len(self.rotors))
        if not self.got_controls:
            self.got_controls = True
            self._event("info", "px4_controls",
                        f"first HIL_ACTUATOR_CONTROLS at t = {self.t_us * 1e-6:.3f} s "
                        f"(PX4 lockstep {'on' if lockstep else 'off'}); "
                        + ("lockstep from here" if self.lockstep and lockstep else "real time"))
        self.last_controls_t_us = self.t_us
        if self.lockstep and lockstep:
            self.lockstep_on = True
            # PX4 stamps it with its clock (hrt_absolute_time), which the last HIL_SENSOR it
            # read set: an answer to an older HIL_SENSOR (in flight when lockstep began) flies
            # its commands but steps nothing, so at most one HIL_SENSOR is ever unanswered
            if msg.time_usec < self.t_us:
                self.counters["stale_controls"] += 1
                self._apply((armed, x))
                return
        elif self.lockstep_on:
            self.lockstep_on = False
            self._event("warning", "lockstep", "PX4 sent HIL_ACTUATOR_CONTROLS without the "
                                               "lockstep flag: real time from here")
        self.queue.append((msg.get_msgId(), (armed, x)))

    def _apply(self, args) -> None:
        armed, x = args
        if armed != self.armed:
            self.armed = armed
            self._event("info", "arming", "PX4 armed: the motors follow HIL_ACTUATOR_CONTROLS"
                        if armed else "PX4 disarmed: motors off")
        self.commands = x

    def _on_command(self, msg) -> None:
        """SET_MESSAGE_INTERVAL for HIL_STATE_QUATERNION (PX4 asks for 5000 us): the fewest IMU
        periods at least that long (5000 us at 250 Hz: every 2nd, 125 Hz)."""
        self.counters["other_in"] += 1
        if int(msg.command) == MAV_CMD_SET_MESSAGE_INTERVAL and \
                int(msg.param1) == HIL_STATE_QUATERNION_ID and msg.param2 > 0:
            n = max(1, math.ceil(msg.param2 / self.period_us - 1e-9))
            self.every["state"] = n
            self._event("info", "state_interval",
                        f"PX4 asked for HIL_STATE_QUATERNION every {msg.param2:g} us: sent every "
                        f"{n} IMU period(s) ({self.sim.imu_rate_hz / n:g} Hz)")

    # ------------------------------------------------------------------ stepping and sending
    def _advance(self) -> None:
        """One IMU period of physics at the held motor commands, then the sensors of its end."""
        thrust, (tx, ty, tz) = motor_wrench(self.commands, self.rotors, self.curve_a)
        phys = self.phys
        t0 = self.t_us
        S, P, EV, dt = phys.S, phys.P, phys.EV, self.dt_s
        ring = self.ft_sock is not None and self.sensors.force_delay_us > 0
        for i in range(self.n_sub):
            self.j += 1
            nev = K.physics_step(S, P, thrust, tx, ty, tz, dt, EV, 0, self.j)
            if nev:
                phys.events.extend((kind, text) for _, kind, text in phys.decode_events(nev))
            if ring:            # the F/T delay ring takes a sample every physics step
                self.sensors.wrench(phys, t0 + (i + 1) * self.period_us // self.n_sub)
        if self.ft_sock is not None and not ring:
            self.sensors.wrench(phys, t0 + self.period_us)
        self.k += 1
        self.t_us = self.k * self.period_us
        self.steps += 1
        self.counters["steps"] = self.steps
        self.counters["lockstep_steps"] = self.lockstep_steps
        if phys.events:
            for kind, text in phys.events:
                self._event("warning" if kind in ("collision", "hard_landing") else "info",
                            kind, text)
            phys.events = []
        self._send_sensors()
        self._record_truth()
        w = watchdog_check(self.t_us, phys.pos, phys.vel, phys.omega, self._run_limit_us)
        if w is not None:
            self.watchdog = w[1]
            self._event("error", w[0], w[1])

    def _out(self, cls, args, mav) -> bytes:
        """One outgoing message (constructor arguments in fieldnames order) as pymavlink's exact
        bytes (wire.fastlink), logged on /mavlink/out/<NAME> as its to_dict()."""
        sp = self._specs.get(cls)
        if sp is None:
            sp = self._specs[cls] = self.codec.spec(cls)
        raw = self.codec.frame(sp.payload(args), sp.msg_id, sp.extra, mav.seq, mav.srcSystem,
                               mav.srcComponent)
        mav.seq = (mav.seq + 1) % 256
        self.counters["packets_out"] += 1
        if self.recorder is not None:
            self.recorder.record(self._topics.setdefault(cls, f"/mavlink/out/{sp.name}"),
                                 self.t_us * 1000, sp.record(args))
        return raw

    def sensor_values(self):
        """The noisy HIL_SENSOR quantities of the current state and period k (accel, gyro, mag,
        pressure, temperature, fields_updated); draws the period's noise."""
        phys = self.phys
        k = self.k
        q = phys.quat
        dt = self.period_s
        accel = self.noise.accel(phys.specific_force_frd_m_s2, dt)
        gyro = self.noise.gyro(phys.omega, dt)
        mag_due = (k - 1) % self.every["mag"] == 0
        baro_due = (k - 1) % self.every["baro"] == 0
        if mag_due:
            self._mag = self.noise.mag(self.world.mag_body_gauss(q))
        if baro_due:
            pos = phys.pos
            self._pressure_pa = self.noise.baro(self.world.pressure_pa(pos))
            self._temperature_c = self.world.temperature_c(pos)
        return (accel, gyro, self._mag, self._pressure_pa, self._temperature_c,
                FL.fields_updated(mag_due, baro_due))

    def _send_sensors(self) -> None:
        m = self.mod
        t = self.t_us
        k = self.k
        phys = self.phys
        accel, gyro, mag, pres, temp, bits = self.sensor_values()
        out = [self._out(m.MAVLink_hil_sensor_message,
                         FL.hil_sensor(t, accel, gyro, mag, pres, temp, bits), self.mav)]
        pos, vel, q = phys.pos, phys.vel, phys.quat
        if (k - 1) % self.every["gps"] == 0:
            gp, gv = self.noise.gps(pos, vel)
            lat, lon, alt = self.world.geodetic(gp)
            out.append(self._out(m.MAVLink_hil_gps_message, FL.hil_gps(
                t, lat, lon, alt, gv, self.sim.gps_eph_m, self.sim.gps_epv_m,
                self.sim.gps_satellites), self.mav))
        if (k - 1) % self.every["state"] == 0:
            lat, lon, alt = self.world.geodetic(pos)
            out.append(self._out(m.MAVLink_hil_state_quaternion_message,
                                 FL.hil_state_quaternion(
                                     t, q, phys.omega, lat, lon, alt, vel,
                                     accel_ned_m_s2(q, phys.specific_force_frd_m_s2)),
                                 self.mav))
        if self.every["mocap"] and (k - 1) % self.every["mocap"] == 0:
            mp, mq = self.noise.mocap(pos, q)
            out.append(self._out(m.MAVLink_odometry_message,
                                 FL.mocap_odometry(t, mp, mq, self.sim.mocap_position_noise_m,
                                                   self.sim.mocap_attitude_noise_rad),
                                 self.mav))
        if (k - 1) % self.every["heartbeat"] == 0:
            out.append(self._out(m.MAVLink_heartbeat_message, (
                MAV_TYPE_GENERIC, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE, 3), self.mav))
        try:
            self.conn.sendall(b"".join(out))
        except ConnectionError:                     # reset / broken pipe: PX4 is gone
            raise self._closed(" (reset)") from None
        except (socket.timeout, OSError) as e:
            raise self._silent(f"PX4 stopped reading the simulator connection at t = "
                               f"{t * 1e-6:.3f} s: {e}") from None
        if self.ft_sock is not None:
            self._send_wrench(k)

    def _send_wrench(self, k: int) -> None:
        """The F/T sensor device: HEARTBEAT 1 Hz, TOOL_WRENCH (the latest sample) every
        `every["wrench"]` IMU periods; straight to the offboard's port, never through PX4."""
        m = self.mod
        parts = []
        if (k - 1) % self.every["heartbeat"] == 0:
            parts.append(self._out(m.MAVLink_heartbeat_message, (
                px4.FT_SENSOR_MAV_TYPE, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE, 3),
                self.ft_mav))
        if (k - 1) % self.every["wrench"] == 0:
            t_s, f, tau = self.sensors.latest_wrench()
            parts.append(self._out(m.MAVLink_tool_wrench_message, (int(t_s), f, tau),
                                   self.ft_mav))
        if parts:
            try:
                self.ft_sock.sendto(b"".join(parts), self.ft_remote)
                self.counters["ft_datagrams_out"] += 1
            except OSError:
                pass            # nobody listening: a sensor keeps streaming

    def _record_truth(self) -> None:
        if self.recorder is None:
            return
        K.pack_truth(self.phys.S, self._W)
        t_ns = self.t_us * 1000
        self.recorder.record("/truth", t_ns, K.truth_dict(self.t_us, self._W))
        self.recorder.record("/plant/motors", t_ns, {
            "t_s": self.t_us * 1e-6, "armed": self.armed, "commands": list(self.commands),
            "thrust_n": self.phys.thrust_n, "torque_frd_nm": self.phys.torque_frd_nm})
