"""The plant's MAVLink endpoint instance and its run loop (PX4's mavlink_main): `PlantServer`
owns the two links and the PlantCore, runs lockstep or real time, steps the core, and serves
replies and the wall-clock HEARTBEAT while no step is due. Its rooms are mixins from the sibling
modules (receiver, commands, parameters, streams, link); the package docstring has the contract
as built, docs/WIRE.md the wire contract.
"""

from __future__ import annotations

import select
import time

from aerotool.wire import px4, wire
from aerotool.wire.fastlink import Codec
from aerotool.wire.faults import LinkShell, describe
from aerotool.wire.perf import Stats

from ..autopilot import SEV_CRITICAL, SEV_INFO, SEV_WARNING
from ..core import Event, PlantCore
from ..watchdog import check as watchdog_check, run_limit_us
from .commands import Commands
from .ids import HEARTBEAT, ODOMETRY, TOOL_WRENCH
from .link import BindError, Link, _Link
from .missions import Missions
from .parameters import Parameters, ParamTable
from .receiver import Receiver
from .home import HomePosition
from .streams import (
    API_INTERVALS_US, EKF_CAPPED, GCS_INTERVALS_US, GPS_CAPPED, GPS_RATE_HZ, Streams,
    message_builders, odometry_steps, tick_steps,
)
from .timing import Timing

BOOT_RESEND_S = 0.5          # lockstep boot: resend the t_0 bundle this often (wall)
WALL_HEARTBEAT_S = 1.0       # while no step happens, a HEARTBEAT at least this often (wall)
SELECT_MAX_S = 0.1           # the loop notices stop() within this (wall)
REALTIME_MAX_LAG_S = 0.25    # real time: further behind than this, re-anchor instead of bursting
REPLY_HOLD_MAX_S = 0.02      # real time: replies wait for the next bundle only this long (wall)


class PlantServer(Receiver, Commands, Missions, Parameters, Streams, Link):
    """The plant process's main object: `PlantServer(mission, ...).run()` until `stop()`.

    Args: instance (port offset), lockstep (else real time), speed (real-time factor), seed
    (sensor noise, default [sensors] seed), recorder (see the package docstring; None = no logging),
    host (bind address; loopback by default), signing_key (32 bytes: MAVLink 2 signing),
    core (a ready PlantCore, tests), timing (record wall-clock stamps in `self.timing`, a
    `Timing`; None when off). `counters` (dict) counts traffic, garbage and rejections.
    """

    def __init__(self, mission, *, instance: int = 0, lockstep: bool = False, speed: float = 1.0,
                 seed: int | None = None, recorder=None, host: str = "127.0.0.1",
                 signing_key: bytes | None = None, core: PlantCore | None = None,
                 timing: bool = False, run_limit: bool = True, log_motors: bool = False):
        from aerotool.wire import dialect

        self.mission = mission
        self.log_motors = bool(log_motors)   # /plant/motors every step (off: one more record)
        self.mod = dialect.module()
        self.core = core if core is not None else PlantCore(mission, seed=seed)
        self.recorder = recorder
        self.lockstep = bool(lockstep)
        self.speed = float(speed)
        p = mission.plant
        self.physics_rate_hz = p.physics_rate_hz
        self.ekf_rate_hz = p.ekf_rate_hz
        # the period follows the API link's ODOMETRY interval (PX4 ONBOARD default 30 Hz until
        # the offboard asks): one lockstep period = one ODOMETRY sample = one setpoint
        self.odometry_n = odometry_steps(API_INTERVALS_US[ODOMETRY], p.physics_rate_hz,
                                         p.ekf_rate_hz)
        self.core.set_period_steps(self.odometry_n)
        self.period_us = self.core.control_period_us
        self.odometry_us = self.period_us    # the API link's ODOMETRY period (ticks: see below)
        self._sent_odometry = False          # the last publish put ODOMETRY on the API link
        step_us = max(1, 1_000_000 // p.physics_rate_hz)
        ekf_us = int(round(1e6 / p.ekf_rate_hz))
        min_us = {mid: step_us for mid in API_INTERVALS_US}
        min_us.update({mid: max(step_us, ekf_us) for mid in EKF_CAPPED})
        min_us.update({mid: max(step_us, int(round(1e6 / GPS_RATE_HZ))) for mid in GPS_CAPPED})
        self.lockstep_timeout_s = mission.plant.lockstep_timeout_s
        self.params = ParamTable(mission, self.core)   # PX4's parameters (parameters.py)
        # PX4 SITL instance N is MAV_SYS_ID N + 1 (ROMFS/px4fmu_common/init.d-posix/rcS:
        # param set MAV_SYS_ID $((px4_instance+1))); the F/T sensor is part of that system.
        # A MAVLink system id is 1..255: instances from 255 on wrap round (N mod 255 + 1)
        self.sysid = px4.sitl_sysid(instance)
        self.params._store["MAV_SYS_ID"] = self.sysid
        self.counters = {"datagrams_in": 0, "datagrams_out": 0, "packets_in": 0,
                         "packets_out": 0, "garbage": 0, "truncated": 0, "unknown_messages": 0,
                         "unsigned_dropped": 0, "setpoints_bad_type_mask": 0,
                         "setpoints_stale": 0, "attitude_superseded": 0,
                         "commands_in": 0, "lockstep_fallbacks": 0,
                         "realtime_overruns": 0, "sensor_datagrams_in": 0}
        self.links: list[_Link] = []      # the autopilot's links (API, GCS)
        self.sensor: _Link | None = None   # the F/T sensor device
        try:
            self.api = _Link("api", self.mod, host, px4.PLANT_API_PORT + instance,
                             ("127.0.0.1", px4.CLIENT_API_PORT + instance), API_INTERVALS_US,
                             self.period_us, signing_key, 0, min_us=min_us, sysid=self.sysid)
            self.links.append(self.api)
            self.gcs = _Link("gcs", self.mod, host, px4.PLANT_GCS_PORT + instance,
                             ("127.0.0.1", px4.GCS_PORT + instance), GCS_INTERVALS_US,
                             self.period_us, signing_key, 1, min_us=min_us, sysid=self.sysid)
            self.links.append(self.gcs)
            # the F/T sensor: its own device (socket, compid, HEARTBEAT), not an autopilot link;
            # local to the companion computer, so [link] faults and signing do not apply to it
            self.sensor_rate_hz = mission.sensors.force_sensor_rate_hz
            if mission.sensors.force_sensor:
                self.sensor = _Link("sensor", self.mod, host, px4.FT_SENSOR_PORT + instance,
                                    ("127.0.0.1", px4.FT_CLIENT_PORT + instance),
                                    {HEARTBEAT: 1_000_000, TOOL_WRENCH: self._wrench_interval()},
                                    self.period_us, None, 2, compid=px4.FT_SENSOR_COMPID,
                                    sysid=self.sysid)
        except BindError:
            self.close()
            raise
        self._follow_odometry()          # ODOMETRY every period (its interval is the period)
        self._by_sock = {lk.sock: lk for lk in self.links}
        # [link] faults on the plant <-> offboard (API) link, both directions, simulated time
        # (wire.faults.LinkShell: its rules and lockstep bookkeeping, shared with the
        # in-process runner); PX4's rate loop takes a setpoint at the physics step it arrives
        # (inside the period), the paper's acts at its control steps
        self._intra_period = p.rate_controller == "px4"
        shell = LinkShell(mission.link, self._intra_period)
        self.faulty = shell.active
        if self.faulty:
            self.api.shell = shell
            self.api.faults_up, self.api.faults_down = shell.up, shell.down
        self._faults_on = False          # lockstep: from the first step (the boot handshake is
        #                                  perfect); real time: from the start
        self._awaiting = shell.awaiting  # lockstep + faults: stamps (ms) of delivered ODOMETRY
        #                                  whose answers the plant waits for
        self._rx_t_us: int | None = None  # faults: delivery time of what is being handled
        self._t_wall = time.monotonic()  # real time: the wall time of core.t_us
        self._stop = False
        self.watchdog = None             # the watchdog's one line when it stopped the run
        # run_limit False (`aerotool plant` without a mission): until stopped, as PX4 SITL
        self._run_limit_us = run_limit_us(mission) if run_limit else 2 ** 62
        self._stepped = False            # lockstep: the first setpoint has arrived
        self._hello = False              # lockstep boot: a client's HEARTBEAT came in
        self._go = False                 # lockstep: the matching setpoint has been applied
        self._att_answer = False         # ... an attitude setpoint matched (receiver)
        self._rates_in_datagram = False  # the datagram being handled holds a rate setpoint
        self._fallback = False           # lockstep fell back to real time
        self._statustext_id = 0
        m = self.mod
        # message id -> (pymavlink class, builder: telemetry -> constructor arguments)
        from aerotool.mission import geo
        self.home = HomePosition(geo.of_origin(mission.origin))     # home and [origin]
        self._build = message_builders(m, self.counters, self.home, self.core, self.sysid)
        self.codec = Codec(m)
        self._specs = {mid: self.codec.spec(cls) for mid, (cls, _b) in self._build.items()}
        self._out_topic = {mid: f"/mavlink/out/{sp.name}" for mid, sp in self._specs.items()}
        self._frame = self.codec.frame
        self._sp_spec = self.codec.spec(m.MAVLink_set_attitude_target_message)
        self._tel = self.core.telemetry()
        self._sensor_hb = m.MAVLink_heartbeat_message(*wire.sensor_heartbeat())
        self.stats = Stats("plant")
        self._prof = self.stats.profile
        self._encode = None
        self._record_json = getattr(recorder, "record_json", None)
        if self._record_json is not None:
            from aerotool.runlog.log import encode
            self._encode = encode
        self.timing = Timing() if timing else None
        if timing:     # stamp accepted setpoints; the plain method when off (no cost)
            self._on_setpoint_values = self._timed_setpoint_values

    # ------------------------------------------------------------------ public
    def stop(self) -> None:
        """Ask `run()` to return (safe from a signal handler or another thread)."""
        self._stop = True

    def _wrench_interval(self) -> int:
        """TOOL_WRENCH interval of the sensor device, us: its rate, or the ODOMETRY period."""
        hz = self.sensor_rate_hz
        return self.odometry_us if hz <= 0 else max(1, int(round(1e6 / hz)))

    def _follow_odometry(self) -> None:
        """A stream interval changed: ODOMETRY's period on the API link is its interval rounded
        to physics steps, at least the EKF's interval (off (-1) keeps the period); the plant's
        tick (`core` control period, one `_step`) is the largest divisor of that period no
        longer than the fastest stream on any link (streams.tick_steps), so every stream gets
        its rate and ODOMETRY stays exactly periodic. In lockstep a tick whose bundle has no
        ODOMETRY waits for nothing (`_step`)."""
        api = self.api
        pr = self.physics_rate_hz
        iv = api.intervals[ODOMETRY]
        if iv > 0:
            self.odometry_n = odometry_steps(iv, pr, self.ekf_rate_hz)
            api.intervals[ODOMETRY] = (self.odometry_n * 1_000_000) // pr
            last = api.last_odometry_us
            if last is not None:        # the next sample one new period after the last one
                api.next_due[ODOMETRY] = last + api.intervals[ODOMETRY]
        self.odometry_us = (self.odometry_n * 1_000_000) // pr
        fastest = min((v for lk in self.links for mid, v in lk.intervals.items()
                       if mid != HEARTBEAT and v > 0), default=self.odometry_us)
        self.core.set_period_steps(tick_steps(self.odometry_n, fastest, pr))
        self.period_us = per = self.core.control_period_us
        for lk in self.links:
            lk.period_us = per
        if self.sensor is not None:
            self.sensor.period_us = per
            self.sensor.intervals[TOOL_WRENCH] = self._wrench_interval()
            last = api.last_odometry_us
            if self.sensor_rate_hz <= 0 and last is not None:   # with ODOMETRY, before it
                self.sensor.next_due[TOOL_WRENCH] = last + self.odometry_us
            else:
                self.sensor.next_due.pop(TOOL_WRENCH, None)      # from the next bundle on

    def close(self) -> None:
        if self.sensor is not None:
            try:
                self.sensor.sock.close()
            except OSError:
                pass
        for lk in self.links:
            try:
                lk.sock.close()
            except OSError:
                pass

    @property
    def all_counters(self) -> dict:
        """Endpoint counters + the core's (steps, setpoints accepted / rejected, commands)."""
        c = dict(self.counters)
        c.update(self.core.physics.saturation_steps)
        for k, v in self.core.counters.items():
            c[k] = c.get(k, 0) + v
        c["setpoints_rejected"] += self.counters["setpoints_bad_type_mask"]
        if self.faulty:
            for direction, lf in (("up", self.api.faults_up), ("down", self.api.faults_down)):
                for k, v in lf.stats.items():
                    c[f"link_{direction}_{k}"] = v
        return c

    def _faults_text(self) -> str:
        return describe(self.mission.link)

    @property
    def in_lockstep(self) -> bool:
        return self.lockstep and not self._fallback

    def run(self, max_steps: int | None = None) -> None:
        """Serve until `stop()` (or `max_steps` control periods, for tests and benchmarks)."""
        core = self.core
        steps0 = core.counters["steps"]
        self._publish(force_all=True)
        last_resend = time.monotonic()
        wait_start = last_resend
        rt_anchor_wall = last_resend
        rt_anchor_k = core.k
        socks = [lk.sock for lk in self.links]
        sensor_sock = self.sensor.sock if self.sensor is not None else None
        if sensor_sock is not None:
            socks.append(sensor_sock)
        period_us = self.period_us
        period_s = period_us * 1e-6
        stats = self.stats
        prof = self._prof
        stats.mark("ready", core.t_us)
        stats.restart()
        tm = self.timing
        if tm is not None:
            tm.begin(int(rt_anchor_wall * 1e9))
        self._t_wall = rt_anchor_wall
        if self.faulty:
            self._emit(Event(core.t_us, SEV_INFO, self._faults_text(), "link_faults"))
            self._faults_on = not self.lockstep
        while not self._stop:
            if max_steps is not None and core.counters["steps"] - steps0 >= max_steps:
                break
            if self.period_us != period_us:      # SET_MESSAGE_INTERVAL moved the period
                rt_anchor_wall += (core.k - rt_anchor_k) * period_s / self.speed
                rt_anchor_k = core.k
                period_us = self.period_us
                period_s = period_us * 1e-6
            now = time.monotonic()
            if self.in_lockstep:
                if self._go:
                    timeout = 0.0        # nothing to wait for (faults: no answer is due)
                elif not self._stepped:
                    timeout = last_resend + BOOT_RESEND_S - now
                else:
                    timeout = wait_start + self.lockstep_timeout_s - now
            else:
                next_wall = rt_anchor_wall + (core.k + 1 - rt_anchor_k) * period_s / self.speed
                timeout = next_wall - now
                if self._faults_on and self._intra_period:   # wake for the next datagram
                    nd = self.api.faults_down.next_due_us()
                    if nd is not None:
                        timeout = min(timeout, self._t_wall + (nd - core.t_us) * 1e-6 /
                                      self.speed - now)
            timeout = min(max(timeout, 0.0), SELECT_MAX_S)
            if prof:
                stats.lap("other")
            try:
                ready, _, _ = select.select(socks, [], [], timeout)
            except InterruptedError:
                ready = []
            if prof:
                stats.lap("socket")
            for sk in ready:
                if sk is sensor_sock:
                    self._drain_sensor()
                else:
                    self._receive(self._by_sock[sk])
            if self._att_answer:         # an attitude setpoint without a rate one answers
                self._att_answer = False
                if self.in_lockstep and not self._go:
                    self._go = True
            now = time.monotonic()
            if self.in_lockstep:
                if self._go:
                    self._go = False
                    if not self._stepped:
                        self._stepped = True
                        self._faults_on = self.faulty
                        stats.mark("first_setpoint", core.t_us)
                    if tm is not None:
                        self._timed_step(-1)
                    else:
                        self._step()
                    wait_start = time.monotonic()
                    continue
                if not self._stepped:
                    if now - last_resend >= BOOT_RESEND_S or self._hello:
                        self._hello = False
                        last_resend = now
                        self._publish(force_all=True)
                elif now - wait_start >= self.lockstep_timeout_s:
                    self._fallback = True
                    self.counters["lockstep_fallbacks"] += 1
                    self._emit(Event(core.t_us, SEV_WARNING,
                                     f"lockstep: no setpoint for {self.lockstep_timeout_s:g} s, "
                                     f"falling back to real time", "lockstep"))
                    rt_anchor_wall, rt_anchor_k = now, core.k
                    self._t_wall = now
                    self._awaiting.clear()
                self._serve_idle(now)
                continue
            # real time (also after a lockstep fallback)
            next_wall = rt_anchor_wall + (core.k + 1 - rt_anchor_k) * period_s / self.speed
            deadline = next_wall     # (timing) the step's deadline, the one before a re-anchor
            if now - next_wall > REALTIME_MAX_LAG_S:
                self.counters["realtime_overruns"] += 1
                if tm is not None:
                    tm.reanchor_wall_ns.append(int(now * 1e9))
                    tm.reanchor_k.append(core.k)
                    tm.reanchor_lag_ns.append(int((now - next_wall) * 1e9))
                rt_anchor_wall, rt_anchor_k = now, core.k
                next_wall = now
            if now >= next_wall:
                self._t_wall = next_wall     # core.t_us after the step is this wall time
                if tm is not None:
                    self._timed_step(int(deadline * 1e9))
                else:
                    self._step()
                continue
            if self._faults_on and self._intra_period:
                nd = self.api.faults_down.next_due_us()
                if nd is not None and nd <= self._link_now_us():
                    self._flush_faulty(self.api)     # delivered now, between the steps
            if next_wall - now > REPLY_HOLD_MAX_S:
                self._serve_idle(now)

    # ------------------------------------------------------------------ stepping
    def _timed_step(self, deadline_ns: int) -> None:
        """`_step` with --timing: its deadline, wall start and end, and this thread's CPU in it
        and in the loop since the previous step."""
        tm = self.timing
        cpu0 = time.thread_time_ns()
        tm.step_deadline_ns.append(deadline_ns)
        tm.step_start_ns.append(time.monotonic_ns())
        tm.between_cpu_ns.append(cpu0 - tm.cpu_mark_ns)
        self._step()
        tm.cpu_mark_ns = time.thread_time_ns()
        tm.step_cpu_ns.append(tm.cpu_mark_ns - cpu0)
        tm.step_end_ns.append(time.monotonic_ns())

    def _step(self) -> None:
        core = self.core
        prof = self._prof
        if prof:
            self.stats.lap("other")
        if self._faults_on:
            self._deliver_up(self.api)
        core.step()
        if prof:
            self.stats.lap("core")
        if core.events:
            for ev in core.drain_events():
                self._emit(ev)
        rec = self.recorder
        if rec is not None:
            rec.record("/truth", core.t_us * 1000, core.truth())
            if self.log_motors:          # as the simulator of a real PX4 logs it
                ph = core.physics
                rec.record("/plant/motors", core.t_us * 1000, {
                    "t_s": core.t_us * 1e-6, "armed": bool(core.autopilot.armed),
                    "commands": list(core.motor_outputs()), "thrust_n": ph.thrust_n,
                    "torque_frd_nm": ph.torque_frd_nm})
            if prof:
                self.stats.lap("log")
        ph = core.physics
        why = watchdog_check(core.t_us, ph.pos, ph.vel, ph.omega, self._run_limit_us)
        if why is not None:              # diverged or past the run limit: say so, stop
            self._emit(Event(core.t_us, SEV_CRITICAL, why[1], why[0]))
            self.watchdog, self._stop = why[1], True
        self._mission_tick()                 # MISSION_CURRENT / _ITEM_REACHED, transfer timeouts
        self._sent_odometry = False
        self._publish()
        if (self.in_lockstep and not self._faults_on and not self._sent_odometry
                and self.api.intervals[ODOMETRY] > 0):
            self._go = True      # a tick without ODOMETRY: no setpoint answers it, step on
        if self._faults_on:
            self._flush_faulty(self.api)     # what is due now, even when nothing new was queued
            if self.in_lockstep and not self._awaiting:
                self._go = True              # no sample delivered now: no answer to wait for
        if self.stats.enabled:
            self.stats.mark("last_step", core.t_us, again=True)
    def _drain_sensor(self) -> None:
        """The sensor device needs nothing it could receive: datagrams are read and counted; a
        MAVLink peer's address becomes where it sends (as the autopilot's links do)."""
        sl = self.sensor
        while True:
            try:
                data, addr = sl.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError, OSError):
                return
            self.counters["sensor_datagrams_in"] += 1
            if data[:1] in (b"\xfd", b"\xfe"):
                sl.remote = addr

    def _serve_idle(self, now: float) -> None:
        """No step now: send pending replies, and keep the HEARTBEAT alive on the wall clock
        (the sensor device's too)."""
        tel = self.core.telemetry()
        self._tel = tel
        sl = self.sensor
        if sl is not None and now - sl.last_hb_wall >= WALL_HEARTBEAT_S:
            sl.outbox.append(self._sensor_hb.pack(sl.mav))
            sl.mav.seq = (sl.mav.seq + 1) % 256
            sl.last_hb_wall = now
            self._flush(sl)
        for lk in self.links:
            if now - lk.last_hb_wall >= WALL_HEARTBEAT_S or (tel.state_seq, tel.system_status) \
                    != lk.hb_state:
                self._queue_args(lk, HEARTBEAT, [wire.heartbeat(tel), None])
            self._flush(lk)
