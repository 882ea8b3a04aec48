"""One process, no sockets: the plant core and the offboard core wired directly (docs/ARCHITECTURE.md).

`fly_in_process(mission, ...)` is the supported way to run a mission as a library call (what a
sweep uses); it reproduces `aerotool fly`'s lockstep run step for step, same /truth
(tests/aerotool/test_inprocess_equivalence.py); its docstring has the wire emulation's rules.
Faulty links: `aerotool.inprocess.linkloop`; the fused compiled loop:
`aerotool.inprocess.fastloop` (DEVNOTES "The compiled fast paths"). The top layer: with
aerotool.fly, the one place that imports both sides.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from aerotool.wire import px4, wire

EXT_SYS_STATE_INTERVAL_US = wire.EXT_SYS_STATE_INTERVAL_US     # what the client asks for
_COMMANDS = {
    "arm": (400, (1.0,)),
    "disarm": (400, (0.0,)),
}


def request_command(req: str) -> tuple[int, tuple]:
    """A controller request ("arm", "disarm", "offboard", "hold", "land") as the MAVLink command
    the client sends for it: (command id, params)."""
    if req in _COMMANDS:
        return _COMMANDS[req]
    main, sub = px4.MODES[req.upper()]
    return 176, (float(px4.BASE_MODE_CUSTOM_MODE_ENABLED), float(main), float(sub))


@dataclass
class InProcessResult:
    """The outcome of one in-process run, and what it recorded (lists of dicts, per step)."""
    outcome: str | None
    t_end_s: float
    truth: list = field(default_factory=list)
    status: list = field(default_factory=list)
    events: list = field(default_factory=list)     # (t_s, source, level/severity, name, text)
    stats: dict = field(default_factory=dict)      # steps, fused-loop steps and segments


class _Wire:
    """What the offboard client knows of the plant (see fly_in_process's doc), and what the plant
    receives of the controller: the plant's message fields and the client's reading of them,
    both by wire.wire's rules."""

    def __init__(self, plant, rounding: bool):
        self.rounding = rounding
        self.ext_interval_us = max(EXT_SYS_STATE_INTERVAL_US, plant.control_period_us)
        self.period_us = plant.control_period_us
        tel = plant.telemetry()
        self.ext_landed = self._landed(tel)     # the boot bundle
        self.ext_next_us = tel.t_us + self.ext_interval_us
        self.rates_requested = False
        self.wrench = None            # the last usable TOOL_WRENCH (time, force, torque)

    def publish(self, tel) -> None:
        """The plant's bundle at tel.t_us: EXTENDED_SYS_STATE when due."""
        if not self.rounding or self.ext_due(tel.t_us):
            self.ext_landed = self._landed(tel)

    def ext_due(self, t: int) -> bool:
        """Whether the bundle of t carries EXTENDED_SYS_STATE (its schedule moves on)."""
        due = t if self.ext_next_us is None else self.ext_next_us
        send, self.ext_next_us = wire.stream_due(t, self.period_us, due, self.ext_interval_us)
        return send

    @staticmethod
    def _landed(tel) -> bool:
        """The landed state as EXTENDED_SYS_STATE carries it and the client reads it."""
        return wire.is_landed(wire.extended_sys_state(tel)[1])

    def request_rates(self) -> None:
        """The client's SET_MESSAGE_INTERVAL (with its first setpoint): the plant restarts the
        EXTENDED_SYS_STATE schedule at its next bundle."""
        self.rates_requested = True
        if self.rounding:
            self.ext_next_us = None

    def sample(self, tel, Sample):
        """The Sample the client builds, or None when it would drop the ODOMETRY."""
        if not self.rounding:
            return Sample(tel.t_us, tel.position_ned_m, tel.velocity_ned_m_s,
                          tel.quaternion_wxyz, tel.body_rates_frd_rad_s, tel.wrench_time_us,
                          tel.force_frd_n, tel.torque_frd_nm, tel.armed, tel.mode,
                          self.ext_landed)
        odo = wire.received_odometry(wire.odometry(tel))
        if not self.odometry_ok(odo):
            return None
        self.sensor(tel)
        hb = wire.heartbeat(tel)      # mode and arming as the HEARTBEAT shows them
        return self.received(odo, Sample, wire.armed(hb[2]), px4.mode_name(hb[3]),
                             self.ext_landed)

    @staticmethod
    def odometry_ok(odo) -> bool:
        """The client's check of a received ODOMETRY (t, p, v, q, w)."""
        t, p, v, q, w = odo
        return wire.odometry_ok(t, (*p, *v, *w), q)

    def sensor(self, tel) -> None:
        """The F/T sensor device's TOOL_WRENCH of tel, as the client holds it (the last usable)."""
        wt, ft, tq = wire.received_wrench(wire.tool_wrench(tel))
        if wire.wrench_ok(wt, ft, tq):
            self.wrench = (int(wt), ft, tq)

    def received(self, odo, Sample, armed: bool, mode, landed: bool):
        """The client's Sample of a received ODOMETRY, the wrench held and the link's state."""
        t, p, v, q, w = odo
        wt, ft, tq = self.wrench if self.wrench is not None else (None, (0.0, 0.0, 0.0),
                                                                  (0.0, 0.0, 0.0))
        return Sample(t, p, v, wire.unit(q), w, wt, ft, tq, armed, mode, landed)

    def setpoint(self, out, t_us: int = 0):
        """(roll, pitch, yaw rates, thrust) as the plant receives them (the client's
        SET_ATTITUDE_TARGET fields for `out` answering the sample stamped t_us)."""
        fields = wire.setpoint_fields(t_us, out.rates_sp_frd_rad_s, out.thrust_norm)
        if not self.rounding:
            return fields[5], fields[6], fields[7], fields[8]
        return wire.received_setpoint(fields)


def fly_in_process(mission, *, seed: int | None = None, recorder=None, wire_rounding: bool = True,
                   keep: bool = True, max_duration_s: float | None = None,
                   on_step=None, accel: bool | None = None, metrics=None) -> InProcessResult:
    """Fly `mission` with both cores in this process until the controller is done.

    recorder: optional LogWriter-like object (record/event) receiving /truth, /offboard/status and
    /events as the two-process run would. keep: collect truth/status in the result.
    on_step(plant, sample, output): optional hook, e.g. for a sweep's own metrics (every step
    then runs in Python). accel: the compiled kernels (None: unless AEROTOOL_NUMBA=0).
    metrics: optional accumulator fed while the run flies: `metrics.rows(rows, phase)` with each
    fused segment's rows (numpy (n, inprocess.fastloop.ROW), valid only during the call) and
    `metrics.step(truth, status)` with each step the Python loop answers; no records are built
    for it. res.stats then also holds the physics steps and each axis's saturated steps.

    `fly_in_process(mission, ...)` is the supported way to run a mission as a library call (what a
    parameter sweep uses). It reproduces the two-process lockstep run of `aerotool fly` step for
    step, so that its /truth is the same (tests/aerotool/test_inprocess_equivalence.py holds them equal):

    - at each t_k the plant's telemetry becomes the controller's `Sample` as the offboard client
      builds it from the MAVLink fields (`_Wire`): float32 position, velocity, quaternion (then made
      unit again, as the client does), body rates, force and torque; the force sample's own time
      stamp; mode and arming as the HEARTBEAT shows them (sent at once on every change, so current);
      the landed state as EXTENDED_SYS_STATE shows it, at its 5 Hz schedule (sent at boot and, once
      the client's SET_MESSAGE_INTERVAL answering the first bundle has reset it, every 200 ms from
      the next bundle on); a sample the client would drop is not answered;
    - the controller's setpoint goes back as float32 fields (non-finite values as zeros, as the
      client sends them), stamped with the sample's time; then its requests (arm, modes) as
      commands, in the client's order; then the plant integrates to t_{k+1};
    - the run ends, as the client's, at the controller's outcome or when the sample time passes the
      time limit (then with a "hold" request).
    `wire_rounding=False` couples the cores ideally instead (exact values, the landed state of the
    moment). A mission with `[link]` faults flies over the same fault model as the wire's
    (wire.faults.LinkShell, its seeds and delivery times): `linkloop` runs the plant
    endpoint's and the client's parts of that contract (one datagram each way per bundle and answer,
    HEARTBEAT / EXTENDED_SYS_STATE / STATUSTEXT / TIMESYNC / COMMAND_ACK carried, lost, delayed,
    duplicated and reordered with it, TIMESYNC latency and its compensation) and gives the wire's
    /truth; it runs the unfused Python loop (the fused compiled loop takes perfect links only), and
    needs `wire_rounding`.

    Speed: with the compiled kernels (default; AEROTOOL_NUMBA=0 or accel=False for the reference
    code alone) the steady steps run in `fastloop` (one compiled loop for both cores), the
    others here with the reference code; both give the same numbers. `keep=False` skips the per-step
    records (the fastest sweep), `on_step` (a per-step Python hook) disables the fused loop;
    `metrics` (an accumulator such as aerotool.sweep.metrics.RunMetrics) sees every step while the
    run flies, the fused loop's as raw rows, without building the records (what `aerotool sweep`
    uses).
    """
    from aerotool.offboard.core import OffboardCore, Sample
    from aerotool.sitl_plant.core import PlantCore, accel_default
    from aerotool.wire.faults import LinkFaults

    from aerotool.offboard.period import PeriodMeter
    from aerotool.sitl_plant.endpoint.streams import odometry_steps

    faulty = LinkFaults(mission.link).active
    if faulty and not wire_rounding:
        raise ValueError("[link] faults need wire_rounding (the link carries the wire's fields)")
    if not mission.sensors.force_sensor:
        raise ValueError("[sensors] force_sensor = false: the offboard refuses to fly without "
                         "its F/T sensor; `aerotool fly` shows that (the in-process run has none "
                         "to miss)")
    if accel is None:
        accel = accel_default()
    plant = PlantCore(mission, seed=seed, accel=accel)
    # the rate the offboard asks for, as the plant's API link grants it (capped at the EKF's),
    # from the start: the two-process plant switches to it before its first step
    c, p = mission.controller, mission.plant
    plant.set_period_steps(odometry_steps(1e6 / c.telemetry_rate_hz, p.physics_rate_hz,
                                          p.ekf_rate_hz))
    hz = mission.sensors.force_sensor_rate_hz
    if hz > 0 and int(round(1e6 / hz)) != plant.control_period_us:
        raise ValueError("[sensors] force_sensor_rate_hz other than the control rate: the "
                         "in-process run samples the F/T sensor once per period; fly it with "
                         "`aerotool fly`")
    ctrl = OffboardCore(mission, accel=accel)
    meter = PeriodMeter(c.telemetry_rate_hz)     # the client's measured control period
    meter.request()                              # the client asks before its first answer
    ctrl.set_period(meter.period_s)
    wire = _Wire(plant, wire_rounding)
    limit_s = max_duration_s or mission.run.max_duration_s
    log = _Record(recorder, keep, metrics, on_step)
    if faulty:
        from aerotool.inprocess.linkloop import fly_linked
        return fly_linked(mission, plant, ctrl, meter, wire, log, limit_s)
    fast = None
    if accel and plant.accelerated and ctrl.accelerated and on_step is None and wire_rounding:
        from aerotool.inprocess.fastloop import FastLoop
        fast = FastLoop(plant, ctrl)
    limit_us = int(limit_s * 1e6)
    res = log.res
    record = keep or recorder is not None or metrics is not None
    build = keep or recorder is not None          # the records as dicts (metrics needs none)
    steps = fused = 0
    after_events = False
    while True:
        out = None
        if fast is not None and not after_events and ctrl.collision is None and fast.ready():
            # (a collision the plant reported is answered by the reference step: the abort)
            n, out, rows, evs = fast.run(wire, limit_us, record, 1 << 30)
            steps += n
            fused += n
            if rows is not None and metrics is not None:
                metrics.rows(rows, ctrl.phase)
            if rows is not None and build:
                times, truth, status = fast.records(rows)
                if keep:
                    res.truth.extend(truth)
                    res.status.extend(status)
                if recorder is not None:
                    for t_rec, tr, st in zip(times, truth, status):
                        recorder.record("/truth", t_rec * 1000, tr)
                        recorder.record("/offboard/status", t_rec * 1000, st)
            if out is not None:          # the loop answered the current sample (partly)
                meter.note_last(plant.t_us)
            elif n:                      # ... or the one before it
                meter.note_last(plant.t_us_at(plant.j - plant.n_sub))
            if evs:
                for j, kind, text in evs:
                    plant.events.append(plant.physics_event(j, kind, text))
                after_events = True     # Python drains them in the next iteration, as it would
        else:
            after_events = False
        tel = plant.telemetry()
        t_us = tel.t_us
        s = None
        if out is None:
            s = wire.sample(tel, Sample)
            if s is not None:
                T = meter.add(s.t_us)
                if T is not None:
                    ctrl.set_period(T)
                log.meter_warning(meter, t_us)
                out = ctrl.step(s)
        steps += 1
        if out is not None:
            log.answered(plant, s, out, t_us, plant.truth())
        requests = log.outcome(out, t_us, limit_us, limit_s)
        if out is not None:
            plant.setpoint(*wire.setpoint(out, t_us), t_us // 1000)
            if not wire.rates_requested:
                wire.request_rates()
        for req in requests:
            plant.command(*request_command(req))
        for ev in plant.drain_events():
            log.plant_event(ev)
            note_text(ctrl, ev.text, ev.t_us)     # what the client reads from STATUSTEXT
        if res.outcome is not None:
            log.outcome_event(t_us)
            break
        plant.step()
        if plant.events:                 # Python drains this step's events before the next
            after_events = True          # sample is answered, as the client would read them
        wire.publish(plant.telemetry())
    return log.finish(plant, steps, fused, fast.stats["segments"] if fast is not None else 0)


SEV_LEVEL = {0: "fatal", 1: "fatal", 2: "error", 3: "error", 4: "warning", 5: "info", 6: "info",
             7: "debug"}
"""MAV_SEVERITY -> the log's level (sitl_plant.endpoint.streams.severity_level)."""


def note_text(ctrl, text: str, t_us: int) -> None:
    """A whole STATUSTEXT as the client reads it: a collision or a saturation for the core."""
    reason = wire.collision_reason(text)
    if reason is not None:
        ctrl.note_collision(reason)
    elif wire.is_saturation_text(text):
        ctrl.note_saturation(text, t_us)


class _Record:
    """What a run records (the result's lists, the recorder, the sweep's metrics, the hook)."""

    note_text = staticmethod(note_text)              # the client's rules, for linkloop
    request_command = staticmethod(request_command)

    def __init__(self, recorder, keep: bool, metrics, on_step):
        self.res = InProcessResult(outcome=None, t_end_s=0.0)
        self.recorder, self.keep, self.metrics, self.on_step = recorder, keep, metrics, on_step

    def offboard_event(self, t_us: int, level: str, name: str, text: str) -> None:
        self.res.events.append((t_us * 1e-6, "offboard", level, name, text))
        if self.recorder is not None:
            self.recorder.event(t_us * 1000, level, name, text)

    def plant_event(self, ev) -> None:
        self.res.events.append((ev.t_us * 1e-6, "plant", ev.severity, ev.name, ev.text))
        if self.recorder is not None:
            self.recorder.event(ev.t_us * 1000, SEV_LEVEL.get(ev.severity, "info"), ev.name,
                                ev.text)

    def meter_warning(self, meter, t_us: int) -> None:
        why = meter.warning()
        if why is not None:
            self.offboard_event(t_us, "warning", "telemetry_rate", why)

    def truth(self, t_us: int, truth: dict) -> None:
        if self.keep:
            self.res.truth.append(truth)
        if self.recorder is not None:
            self.recorder.record("/truth", t_us * 1000, truth)

    def status(self, plant, s, out, t_us: int, truth: dict) -> None:
        """The controller's answer to the sample s stamped t_us (`truth`: the plant's then)."""
        if self.keep:
            self.res.status.append(out.status)
        if self.recorder is not None:
            self.recorder.record("/offboard/status", t_us * 1000, out.status)
        for level, name, text in out.events:
            self.offboard_event(t_us, level, name, text)
        if self.on_step is not None:
            self.on_step(plant, s, out)
        if self.metrics is not None:
            self.metrics.step(truth, out.status)

    def answered(self, plant, s, out, t_us: int, truth: dict) -> None:
        """A perfect link's step: the plant's truth before it and the answer, both at t_us."""
        self.truth(t_us, truth)
        self.status(plant, s, out, t_us, truth)

    def outcome(self, out, t_us: int, limit_us: int, limit_s: float) -> list:
        """The client's rule after an answer (None: no answer): the controller's outcome, or
        the time limit passed by the sample time (then "hold"). The requests to send."""
        res = self.res
        requests = list(out.requests) if out is not None else []
        if out is not None and out.done and res.outcome is None:
            res.outcome = out.outcome or "completed"
        elif t_us > limit_us and res.outcome is None:
            res.outcome = f"aborted: time limit of {limit_s:g} s reached"
            requests.append("hold")
        return requests

    def outcome_event(self, t_us: int) -> None:
        res = self.res
        if self.recorder is not None:
            self.recorder.event(t_us * 1000, "info" if res.outcome == "completed" else "error",
                                "outcome", res.outcome)

    def finish(self, plant, steps: int, fused: int, segments: int) -> InProcessResult:
        res = self.res
        res.t_end_s = plant.t_us * 1e-6
        res.stats = {"steps": steps, "fused_steps": fused, "segments": segments}
        if self.metrics is not None:
            res.stats["physics_steps"] = plant.j
            res.stats.update(plant.physics.saturation_steps)
        # by time, as the two-process log orders them (the fused loop hands over the plant's
        # events of a block when it stops, after the controller's of the same block)
        res.events.sort(key=lambda e: e[0])
        return res
