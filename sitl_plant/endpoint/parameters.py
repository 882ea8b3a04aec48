"""The plant's parameters (PX4's mavlink_parameters): a small read-only table of PX4 parameters
so that clients asking for parameters do not stall; PARAM_REQUEST_LIST / _READ answered with
PARAM_VALUE, PARAM_SET echoes the current value (nothing is writable yet). INT32 values go
byte-wise in the float field (PARAM_ENCODE_BYTEWISE, as PX4 does).
"""

from __future__ import annotations

import struct


def params_table(mission):
    """A few read-only PX4 parameters so that clients asking for parameters do not stall."""
    p = mission.plant
    return [("COM_OF_LOSS_T", float(p.offboard_loss_timeout_s), 9),
            ("COM_OBL_RC_ACT", 0 if p.failsafe_action == "hold" else 2, 6),
            ("COM_DISARM_LAND", 2.0, 9),
            ("MPC_LAND_SPEED", float(p.land_speed_m_s), 9),
            ("MIS_TAKEOFF_ALT", float(mission.task.takeoff_altitude_m), 9),
            ("SYS_HITL", 0, 6),
            ("MAV_SYS_ID", 1, 6)]


class Parameters:
    """PlantServer's parameter protocol (a mixin; the table is `self.params`)."""

    def _on_param_list(self, lk) -> None:
        for i in range(len(self.params)):
            self._queue(lk, self._param_value(i))

    def _param_value(self, i: int):
        name, value, ptype = self.params[i]
        if ptype == 6:   # INT32, byte-wise in the float field (PARAM_ENCODE_BYTEWISE)
            fval = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        else:
            fval = float(value)
        return self.mod.MAVLink_param_value_message(name.encode(), fval, ptype, len(self.params), i)

    def _on_param_read(self, lk, msg, by_name: bool = False) -> None:
        pid = msg.param_id
        if isinstance(pid, (bytes, bytearray)):
            pid = pid.decode("ascii", errors="replace")
        pid = pid.rstrip("\x00")
        idx = -1 if by_name else getattr(msg, "param_index", -1)
        for i, (name, _v, _t) in enumerate(self.params):
            if (idx >= 0 and i == idx) or (idx < 0 and name == pid):
                self._queue(lk, self._param_value(i))
                return
