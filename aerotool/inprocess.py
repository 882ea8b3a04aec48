"""One process, no sockets: the plant core and the offboard core wired directly (ARCHITECTURE.md).

What a test or a parameter sweep uses. The sequence is the lockstep one: at each t_k the plant's
telemetry becomes the controller's `Sample` (rounded to float32 like the MAVLink fields, unless
`wire_rounding=False`), the controller's setpoint is applied, then its commands, then the plant
integrates to t_{k+1}.

This module sits in the top layer: it is the one place that imports both sides.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from wirelog import px4

_F3 = struct.Struct("<3f")
_F4 = struct.Struct("<4f")


def _r3(v):
    return _F3.unpack(_F3.pack(*v))


def _r4(v):
    return _F4.unpack(_F4.pack(*v))


def _id(v):
    return tuple(v)


LANDED_STATE_ON_GROUND = 1
_COMMANDS = {
    "arm": (400, (1.0,)),
    "disarm": (400, (0.0,)),
}


@dataclass
class InProcessResult:
    """The outcome of one in-process run, and what it recorded (lists of dicts, per step)."""
    outcome: str | None
    t_end_s: float
    truth: list = field(default_factory=list)
    status: list = field(default_factory=list)
    events: list = field(default_factory=list)     # (t_s, source, level/severity, name, text)


def fly_in_process(mission, *, seed: int | None = None, recorder=None, wire_rounding: bool = True,
                   keep: bool = True, max_duration_s: float | None = None,
                   on_step=None) -> InProcessResult:
    """Fly `mission` with both cores in this process until the controller is done.

    recorder: optional LogWriter-like object (record/event) receiving /truth, /offboard/status and
    /events as the two-process run would. keep: collect truth/status in the result.
    on_step(plant, sample, output): optional hook, e.g. for a sweep's own metrics.
    """
    from offboard.core import OffboardCore, Sample
    from sitl_plant.core import PlantCore

    plant = PlantCore(mission, seed=seed)
    ctrl = OffboardCore(mission)
    r3, r4 = (_r3, _r4) if wire_rounding else (_id, _id)
    limit_us = int((max_duration_s or mission.run.max_duration_s) * 1e6)
    res = InProcessResult(outcome=None, t_end_s=0.0)
    sev_level = {0: "fatal", 1: "fatal", 2: "error", 3: "error", 4: "warning", 5: "info",
                 6: "info", 7: "debug"}
    while True:
        tel = plant.telemetry()
        t_us = tel.t_us
        s = Sample(
            t_us=t_us,
            position_ned_m=r3(tel.position_ned_m),
            velocity_ned_m_s=r3(tel.velocity_ned_m_s),
            quaternion_wxyz=r4(tel.quaternion_wxyz),
            body_rates_frd_rad_s=r3(tel.body_rates_frd_rad_s),
            wrench_time_us=tel.wrench_time_us,
            force_frd_n=r3(tel.force_frd_n),
            torque_frd_nm=r3(tel.torque_frd_nm),
            armed=tel.armed,
            mode=tel.mode,
            landed=tel.landed_state == LANDED_STATE_ON_GROUND,
        )
        out = ctrl.step(s)
        truth = plant.truth()
        if keep:
            res.truth.append(truth)
            res.status.append(out.status)
        if recorder is not None:
            recorder.record("/truth", t_us * 1000, truth)
            recorder.record("/offboard/status", t_us * 1000, out.status)
        for level, name, text in out.events:
            res.events.append((t_us * 1e-6, "offboard", level, name, text))
            if recorder is not None:
                recorder.event(t_us * 1000, level, name, text)
        if on_step is not None:
            on_step(plant, s, out)
        r = out.rates_sp_frd_rad_s
        plant.setpoint(r[0], r[1], r[2], out.thrust_norm, t_us // 1000)
        for req in out.requests:
            if req in _COMMANDS:
                cmd, params = _COMMANDS[req]
            else:
                main, sub = px4.MODES[req.upper()]
                cmd, params = 176, (float(px4.BASE_MODE_CUSTOM_MODE_ENABLED), float(main),
                                    float(sub))
            plant.command(cmd, params)
        for ev in plant.drain_events():
            res.events.append((ev.t_us * 1e-6, "plant", ev.severity, ev.name, ev.text))
            if recorder is not None:
                recorder.event(ev.t_us * 1000, sev_level.get(ev.severity, "info"), ev.name,
                               ev.text)
        if out.done:
            res.outcome = out.outcome
            if recorder is not None:
                recorder.event(t_us * 1000, "info" if out.outcome == "completed" else "error",
                               "outcome", out.outcome or "")
            break
        if t_us >= limit_us:
            res.outcome = f"aborted: time limit of {limit_us / 1e6:g} s reached"
            break
        plant.step()
    res.t_end_s = plant.t_us * 1e-6
    return res
