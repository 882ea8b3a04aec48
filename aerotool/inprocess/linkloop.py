"""The in-process run over a faulty link (a mission with `[link]`): `fly_linked`, called by
aerotool.inprocess.fly_in_process, over wire.faults.LinkShell (the plant endpoint's own).

It plays the plant endpoint's and the client's parts in lockstep on plain tuples; `fly_linked`'s
docstring lists them. DEVNOTES "Link faults and latency" has the contract (the "In process"
item: what is played and what is not).
"""

from __future__ import annotations

from aerotool.offboard.client import MAV_RESULT_NAMES, TIMESYNC_EVERY
from aerotool.wire import px4, wire
from aerotool.wire.faults import LinkShell, describe

HEARTBEAT_INTERVAL_US = 1_000_000      # the API link's (sitl_plant.endpoint.streams, ONBOARD)
NO_SAMPLE_AFTER_LIMIT_US = 1_000_000   # a link that delivers nothing: the run ends this long
#                                        after its time limit (the client's plant-loss check)


def _immediate(item) -> bool:
    """Acted on at its delivery time inside the period (setpoints, TIMESYNC); commands wait."""
    return item[0] != "cmd"


def _last_chunk(text: str) -> str:
    """The last STATUSTEXT chunk of `text` as the client decodes it (its `statustexts`)."""
    return wire.statustext_chunks(text)[-1].decode(errors="replace")


class _Plant:
    """The plant endpoint's side of the faulty API link (fly_linked's doc)."""

    def __init__(self, plant, shell: LinkShell, wire_, log):
        self.plant, self.shell, self.wire, self.log = plant, shell, wire_, log
        self.outbox: list = []
        tel = plant.telemetry()
        self.hb_state = (tel.state_seq, tel.system_status)     # the boot bundle's HEARTBEAT
        self.hb_next_us = tel.t_us + HEARTBEAT_INTERVAL_US

    def emit(self, ev) -> None:
        """An event: /events and a STATUSTEXT in the next bundle."""
        self.log.plant_event(ev)
        if not wire.log_only(ev.name, ev.text):      # as the endpoint's _emit
            self.outbox.append(("text", ev.text))

    def handle(self, item, t_del: int | None, t0: int) -> None:
        """One item of a delivered datagram (t_del None: the perfect boot handshake)."""
        plant = self.plant
        kind = item[0]
        if kind == "sp":
            _k, ms, roll, pitch, yaw, thrust = item
            plant.setpoint(roll, pitch, yaw, thrust, ms, t_del)
        elif kind == "ts":                # tc1: when it arrived (PX4's loop) or the step's time
            t = t_del if self.shell.intra_period and t_del is not None else t0
            self.outbox.append(("ts", t * 1000, item[1]))
        else:
            _k, cmd, params = item
            seq = plant.state_seq
            result, _text = plant.command(cmd, params)
            for ev in plant.drain_events():
                self.emit(ev)
            if plant.state_seq != seq:   # the very next HEARTBEAT shows the change
                self.heartbeat(plant.telemetry())
            self.outbox.append(("ack", cmd, result))

    def heartbeat(self, tel) -> None:
        hb = wire.heartbeat(tel)
        self.outbox.append(("hb", hb[2], hb[3]))
        self.hb_state = (tel.state_seq, tel.system_status)

    def step(self) -> list:
        """One period: deliver and act, step, send the bundle; what the down link delivers."""
        plant, shell = self.plant, self.shell
        t0 = plant.t_us
        per = plant.control_period_us
        for t_del, _meta, _items, now in shell.deliver_up(t0, per, _immediate):
            for it in now:
                self.handle(it, t_del, t0)
        plant.step()
        for ev in plant.drain_events():
            self.emit(ev)
        tel = plant.telemetry()
        t = tel.t_us
        self.log.truth(t, plant.truth())
        self.wire.sensor(tel)                    # the F/T sensor's own (perfect) link
        state = (tel.state_seq, tel.system_status)
        if state != self.hb_state:               # the API link's HEARTBEAT schedule
            self.heartbeat(tel)
            self.hb_next_us = t + HEARTBEAT_INTERVAL_US
        elif t + per > self.hb_next_us:
            self.heartbeat(tel)
            nxt = self.hb_next_us + HEARTBEAT_INTERVAL_US
            self.hb_next_us = nxt if nxt > t else t + HEARTBEAT_INTERVAL_US
        if self.wire.ext_due(t):
            self.outbox.append(("ext", wire.extended_sys_state(tel)[1]))
        self.outbox.append(("odo", wire.received_odometry(wire.odometry(tel))))
        t_send, until = shell.window(t, per, True, t)
        shell.send_down(t_send, self.outbox, t)
        self.outbox = []
        return shell.deliver_down(until, True)


class _Client:
    """The offboard client's side (fly_linked's doc); `answer` returns the datagram it sends."""

    def __init__(self, mission, plant, ctrl, meter, wire_, log, limit_s: float):
        from aerotool.offboard.core import Sample
        from aerotool.offboard.predictor import LatencyEstimate, Predictor
        from aerotool.mission.model import G_M_S2

        self.plant, self.ctrl, self.meter, self.wire, self.log = plant, ctrl, meter, wire_, log
        self.Sample = Sample
        self.period_us = int(round(1e6 / mission.controller.telemetry_rate_hz))
        self.latency = LatencyEstimate(self.period_us)
        v = mission.vehicle
        self.predictor = (Predictor(v.mass_kg, G_M_S2, v.max_thrust_n, self.period_us,
                                    drag_n_s_m=v.drag_n_s_m)
                          if mission.controller.latency_compensation else None)
        self.armed, self.mode, self.landed = False, None, True
        self.last_t_us = -1               # the last sample answered
        self.answered = 0
        self.texts: list[str] = []        # the last STATUSTEXT chunks (a rejection's reason)
        self.pending: dict[int, str] = {}
        self.limit_s, self.limit_us = limit_s, int(limit_s * 1e6)

    def receive(self, msgs: list):
        """One delivered datagram, in its order; the answer's items if it completed a new
        sample (None otherwise)."""
        odo = None
        for m in msgs:
            kind = m[0]
            if kind == "hb":
                self.armed, self.mode = wire.armed(m[1]), px4.mode_name(m[2])
            elif kind == "ext":
                self.landed = wire.is_landed(m[1])
            elif kind == "odo":
                if self.wire.odometry_ok(m[1]) and m[1][0] > self.last_t_us:
                    odo = m[1]
            elif kind == "ts":
                if m[1] != 0:             # an answer (tc1 = 0: the boot's, not one)
                    self.latency.add(m[1], m[2])
            elif kind == "text":
                self.texts.append(_last_chunk(m[1]))
                del self.texts[:-8]
                self.log.note_text(self.ctrl, m[1], max(self.last_t_us, 0))
            elif kind == "ack":
                label = self.pending.pop(m[1], None)
                if label and m[2] != 0:
                    reason = self.texts[-1] if self.texts else ""
                    self.log.offboard_event(
                        max(self.last_t_us, 0), "warning", "command_rejected",
                        f"{label}: {MAV_RESULT_NAMES.get(m[2], m[2])}"
                        + (f" ({reason})" if reason else ""))
        if odo is None:
            return None
        return self.answer(odo)

    def answer(self, odo):
        from aerotool.offboard.predictor import flown_sample

        ctrl, log = self.ctrl, self.log
        s = self.wire.received(odo, self.Sample, self.armed, self.mode, self.landed)
        t = s.t_us
        self.last_t_us = t
        T = self.meter.add(t)
        if T is not None:                 # the client's _set_period
            ctrl.set_period(T)
            self.period_us = per = int(round(T * 1e6))
            self.latency.period_us = per
            if self.predictor is not None:
                self.predictor.period_us = per
        log.meter_warning(self.meter, t)
        pred = self.predictor
        out = ctrl.step(flown_sample(s, pred, self.latency, ctrl.px4_loop, self.period_us))
        args = wire.setpoint_fields(t, out.rates_sp_frd_rad_s, out.thrust_norm)
        items = [("sp", args[0], *wire.received_setpoint(args))]
        if pred is not None:
            pred.record(t, args[5:8], args[8], out.rates_intended_frd_rad_s)
        self.answered += 1
        if self.answered % TIMESYNC_EVERY == 1:
            items.append(("ts", t * 1000))
        log.status(self.plant, s, out, t, self.plant.truth())
        for req in log.outcome(out, t, self.limit_us, self.limit_s):
            cmd, params = log.request_command(req)
            self.pending[cmd] = req if cmd == 400 else f"mode {req.upper()}"
            items.append(("cmd", cmd, params))
        return out, items


def fly_linked(mission, plant, ctrl, meter, wire_, log, limit_s: float):
    """Fly `mission` (its [link] faults active) in lockstep over the fault model; the result
    as fly_in_process's. The run ends at the controller's outcome (as the perfect run), or a
    second past the time limit when no sample came to pass it (then "aborted: ...").

    The link is wire.faults.LinkShell, the plant endpoint's own (sitl_plant/endpoint/link.py):
    the same random draws per datagram, delivery times, lockstep bookkeeping and deferrals. Around
    it fly_linked plays the two processes' parts in lockstep, on plain tuples instead of bytes:
    - the plant (sitl_plant/endpoint: server `_step`, receiver, commands, streams): at each period
      it acts on what the up link delivers for it (setpoints from their delivery time, TIMESYNC
      answered with that time, commands at the period's start), steps, and sends one bundle: the
      replies and STATUSTEXTs queued since the last one, HEARTBEAT (on a state change and at 1 Hz),
      EXTENDED_SYS_STATE (5 Hz) and ODOMETRY; the F/T sensor device's sample goes on its own
      (perfect, local) link; a command changing the state queues a HEARTBEAT at once;
    - the client (offboard/client.py): each delivered datagram updates what it knows (arming and
      mode, landed, latency, collision and saturation reports, command results) in its order; an
      ODOMETRY newer than the last answered is answered once, with the latency compensation
      (offboard.predictor.flown_sample), a TIMESYNC request every TIMESYNC_EVERY answers and the
      core's requests as commands, sent (in lockstep) when that sample was delivered.
    The boot handshake is perfect, as the endpoint's: the first sample is answered and acted on at
    once and the faults start with the first step. Not played (no effect on /truth): parameters, the
    client's HEARTBEAT, the GCS link, the wall clock (the endpoint's wall-clock HEARTBEAT and
    lockstep timeout act only when a wire run stalls for a second or more).
    """
    from aerotool.sitl_plant.autopilot import SEV_INFO
    from aerotool.sitl_plant.core import Event

    shell = LinkShell(mission.link, mission.plant.rate_controller == "px4")
    side = _Plant(plant, shell, wire_, log)
    client = _Client(mission, plant, ctrl, meter, wire_, log, limit_s)
    res = log.res
    t0 = plant.t_us
    side.emit(Event(t0, SEV_INFO, describe(mission.link), "link_faults"))
    log.truth(t0, plant.truth())
    # the boot handshake (perfect): the boot bundle, its answer acted on at once
    tel = plant.telemetry()
    wire_.sensor(tel)
    hb = wire.heartbeat(tel)
    boot = side.outbox + [("hb", hb[2], hb[3]), ("ext", wire.extended_sys_state(tel)[1]),
                          ("odo", wire.received_odometry(wire.odometry(tel)))]
    side.outbox = []
    wire_.request_rates()                # its SET_MESSAGE_INTERVALs come first
    got = client.receive(boot)
    steps = 1
    if got is not None:
        for it in got[1]:
            side.handle(it, None, t0)
    give_up_us = client.limit_us + NO_SAMPLE_AFTER_LIMIT_US
    while res.outcome is None:
        due = side.step()
        steps += 1
        for _t_del, (msgs, _odo_us) in due:
            got = client.receive(msgs)
            if got is None:
                continue
            items = got[1]
            shell.file_up(plant.t_us, (None, items), [items[0][1]], shell.intra_period)
            if res.outcome is not None:
                break
        if res.outcome is None and plant.t_us > give_up_us:
            res.outcome = (f"aborted: time limit of {limit_s:g} s passed with no sample "
                           f"answered since t = {max(client.last_t_us, 0) * 1e-6:.3f} s")
            client.last_t_us = plant.t_us
    log.outcome_event(client.last_t_us)
    return log.finish(plant, steps, 0, 0)
