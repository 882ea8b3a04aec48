"""The plant's command handling: COMMAND_LONG / COMMAND_INT in, COMMAND_ACK (same `command`)
out. The link-level commands (SET / GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, GET_HOME_POSITION,
REQUEST_AUTOPILOT_CAPABILITIES) are answered here, as mavlink_receiver.cpp does
(handle_request_message_command: the message is sent once on the asking link if its stream has
something to send -> ACCEPTED, else DENIED: HOME_POSITION before home is set, the global position
before the estimate is valid; GET_HOME_POSITION is REQUEST_MESSAGE(HOME_POSITION)); the rest (arming, modes, ...) go to the
PlantCore, and a mode or arming change shows in the very next HEARTBEAT on every link.
Contract: docs/WIRE.md ("Commands").
"""

from __future__ import annotations

import math

from aerotool.wire import wire

from ..autopilot import MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED
from .ids import (
    ODOMETRY, AUTOPILOT_VERSION, COMMAND_INT, HEARTBEAT, HOME_POSITION, MAV_CMD_GET_HOME_POSITION,
    MAV_CMD_GET_MESSAGE_INTERVAL,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MAV_CMD_REQUEST_MESSAGE, MAV_CMD_REQUEST_PROTOCOL_VERSION,
    MAV_CMD_SET_MESSAGE_INTERVAL,
)


class Commands:
    """PlantServer's command handler (a mixin)."""

    def _on_command(self, lk, msg) -> None:
        self.counters["commands_in"] += 1
        cmd = msg.command
        frame = None
        if msg.get_msgId() == COMMAND_INT:
            frame = msg.frame
            x, y = float(msg.x), float(msg.y)
            if frame in _GLOBAL_FRAMES:    # lat / lon in degE7 (INT32_MAX: unset, as PX4 reads it)
                x = math.nan if msg.x == _INT32_MAX else msg.x * 1e-7
                y = math.nan if msg.y == _INT32_MAX else msg.y * 1e-7
            params = (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)
        else:
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                      msg.param7)
        follow = []
        if cmd == MAV_CMD_SET_MESSAGE_INTERVAL:
            # PX4 (mavlink_receiver.cpp): FAILED for HEARTBEAT and ids without a stream on this
            # link, ACCEPTED otherwise (also when the rate obtained is capped); param3 (a link
            # data rate) has no meaning here: the plant's links have no data-rate limit
            mid = int(params[0]) if _finite_int(params[0]) else -1
            ok = mid >= 0 and _finite(params[1]) and lk.set_interval(mid, params[1])
            result = MAV_RESULT_ACCEPTED if ok else MAV_RESULT_FAILED
            if ok:          # the tick follows the fastest stream, the period ODOMETRY
                self._follow_odometry()
        elif cmd == MAV_CMD_GET_MESSAGE_INTERVAL:
            if _finite_int(params[0]) and int(params[0]) in lk.intervals:
                mid = int(params[0])
                iv = lk.intervals[mid]
                follow.append(self.mod.MAVLink_message_interval_message(mid, iv if iv > 0 else -1))
                result = MAV_RESULT_ACCEPTED
            else:
                result = MAV_RESULT_DENIED
        elif cmd in (MAV_CMD_REQUEST_MESSAGE, MAV_CMD_GET_HOME_POSITION):
            if cmd == MAV_CMD_GET_HOME_POSITION:
                mid = HOME_POSITION
            else:
                mid = int(round(params[0])) if _finite_int(params[0]) else -1
            msg_out = self._message(mid, self.core.telemetry()) if mid in self._build else None
            if msg_out is None:
                result = MAV_RESULT_DENIED
            else:
                follow.append(msg_out)
                result = MAV_RESULT_ACCEPTED
        elif cmd == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            follow.append(self._message(AUTOPILOT_VERSION, None))
            result = MAV_RESULT_ACCEPTED
        elif cmd == MAV_CMD_REQUEST_PROTOCOL_VERSION:    # mavlink_receiver.cpp: sent, ACCEPTED
            follow.append(self.mod.MAVLink_protocol_version_message(*wire.protocol_version()))
            result = MAV_RESULT_ACCEPTED
        else:
            seq = self.core.state_seq
            result, _text = self.core.command(cmd, params, frame)
            for ev in self.core.drain_events():
                self._emit(ev)
            if self.core.state_seq != seq:   # the very next HEARTBEAT shows the change
                tel = self.core.telemetry()
                self._tel = tel
                for other in self.links:
                    self._queue_args(other, HEARTBEAT, [wire.heartbeat(tel), None])
        self._queue(lk, self.mod.MAVLink_command_ack_message(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))
        for m in follow:
            self._queue(lk, m)


MAV_RESULT_FAILED = 4
_GLOBAL_FRAMES = (0, 3, 5, 6, 10, 11)   # MAV_FRAME_GLOBAL(_INT), _RELATIVE_ALT(_INT), _TERRAIN_ALT(_INT)
_INT32_MAX = 2 ** 31 - 1


def _finite(x) -> bool:
    try:
        return math.isfinite(x)
    except TypeError:
        return False


def _finite_int(x) -> bool:
    try:
        return math.isfinite(x) and abs(x) < 2 ** 31
    except TypeError:
        return False
