"""The plant's MAVLink endpoint (the shell around `PlantCore`), split like PX4's mavlink module;
../shared/design/WIRE.md is the contract, PERFORMANCE.md rules 2-3 shape the I/O.

Rooms: `server` (PlantServer: the instance, lockstep / real-time run loop, stepping), `timing`
(wall-clock stamps for benchmarks/soak.py), `link` (sockets, one datagram per link per step, the
[link] fault shell), `receiver` (parsing, signing, per-message handlers, setpoint lockstep rules),
`commands` (COMMAND_LONG / INT -> COMMAND_ACK), `parameters` (PARAM_*), `streams` (the message
set, per-link intervals, SET_MESSAGE_INTERVAL, the bundle). Message fields: wirelog.wire.

As built (details WIRE.md leaves open):
- Links (instance N adds N): the API link binds 127.0.0.1:14580+N and sends to 127.0.0.1:14540+N
  from boot; the GCS link binds 18570+N and sends to 14550+N; once a peer has sent to a bound
  port, replies on that link go to it. sysid 1, compid 1. Each link has its own sequence numbers,
  parser and message rates (SET_MESSAGE_INTERVAL is per link, like PX4).
- Parsing: every datagram on its own (a truncated packet never swallows the next one). Bad CRC,
  garbage, truncation, unknown ids and (with a signing key) unsigned packets are counted and
  ignored. An unsigned datagram of complete MAVLink 2 packets takes the hot path
  (`wirelog.fastlink`: SET_ATTITUDE_TARGET decoded there, other packets by pymavlink one by one);
  anything else is parsed by pymavlink as a whole. In lockstep the receive stops at the awaited
  setpoint and steps at once.
- Sending: all packets of one step go out in ONE datagram per link (HEARTBEAT, STATUSTEXT,
  replies, then the due telemetry, ODOMETRY last). Rates: API_INTERVALS_US / GCS_INTERVALS_US,
  HEARTBEAT also at once on a mode / arming change. Each message is built once per bundle for
  both links; its log record is encoded once (`recorder.record_json` when there). A link with
  nothing due is skipped.
- Lockstep: publish the bundle for t_k, wait for the SET_ATTITUDE_TARGET with time_boot_ms ==
  t_k // 1000, apply it, integrate to t_{k+1}. At boot resend the t_0 bundle every 0.5 s (wall)
  and at once when a client's HEARTBEAT arrives on the API link. No matching setpoint within
  lockstep_timeout_s (wall) -> STATUSTEXT + event, real time; a setpoint answering the latest
  bundle brings lockstep back. Real time: one step per control period of wall time / speed.
- Link faults (mission `[link]`): both directions of the API link pass through
  wirelog.faults on simulated time; lockstep then waits only for the answers to the ODOMETRY
  samples actually delivered in the step (link.py).
- Logging hook: `recorder.record(topic, t_ns, dict)` for /truth each period and
  /mavlink/{out,in}/<NAME>; `recorder.event(t_ns, level, name, text)` (also sent as STATUSTEXT);
  `recorder.record_json(topic, t_ns, bytes)` if present. t_ns = simulated time.
- Statistics for `aerotool bench` (wirelog.perf, AEROTOOL_STATS / AEROTOOL_PROFILE) and the
  `timing=True` stamps (`Timing`): never in the log.
"""

from .link import BindError
from .server import PlantServer
from .streams import API_INTERVALS_US, GCS_INTERVALS_US, STREAM_ORDER, severity_level
from .timing import Timing

__all__ = ["PlantServer", "Timing", "BindError", "API_INTERVALS_US", "GCS_INTERVALS_US",
           "STREAM_ORDER", "severity_level"]
