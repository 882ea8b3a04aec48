"""The plant's parameters: PX4's parameter protocol (mavlink_parameters.cpp) over one table.

`TABLE`: PX4 name -> `Param(name, type, mission field, effect)`, one line in `_ENTRIES` a
parameter (every [px4] mission key is one too). A PARAM_SET is validated here as the mission
file would be; its effect only calls the autopilot, which applies parameters itself
(`Autopilot.parameters_updated(mission)`, PX4's parameters_updated(); `apply_parameter(name,
value)` for its navigator's constants): nothing here writes the autopilot's tables. The
protocol as PX4 answers it: docs/DEVNOTES.md "Parameters, missions and home", "The plant as
PX4 SITL" and "Where PX4's code corrects".
"""

from __future__ import annotations

import dataclasses
import math
import struct
import zlib
from typing import Any, Callable, NamedTuple

from aerotool.mission import model as M

__all__ = ["Param", "ParamTable", "table", "INT32", "REAL32", "UINT32"]

UINT32, INT32, REAL32 = 5, 6, 9          # MAV_PARAM_TYPE
# MAV_PARAM_ERROR (PX4's mavlink common.xml; 6 and 7 are newer than the dialect's copy)
MAV_PARAM_ERROR_DOES_NOT_EXIST = 1
MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE = 2
MAV_PARAM_ERROR_READ_ONLY = 5
MAV_PARAM_ERROR_TYPE_UNSUPPORTED = 6
MAV_PARAM_ERROR_TYPE_MISMATCH = 7
HASH_PARAM = "_HASH_CHECK"


class Param(NamedTuple):
    """One PX4 parameter: name, MAV_PARAM_TYPE (INT32 / REAL32), the mission field holding its
    value ("section.key", or "" for a constant `default`), its effect on the running core
    (`effect(core, mission)` for a mission field, `effect(core, value)` for a constant: each
    only calls the autopilot, Autopilot.parameters_updated / apply_parameter; None = stored and
    read back only, as PX4 would), a codec (mission value <-> PX4 number) for choices, and the
    default of a constant."""
    name: str
    type: int
    field: str = ""
    effect: Callable | None = None
    codec: dict | None = None          # mission value -> PX4 value (choices)
    default: float = 0.0


# ---------------------------------------------------------------- effects on the running core
def _autopilot(core, mission) -> None:
    """A mission field changed: the autopilot re-reads its parameters from the new mission
    (sitl_plant.autopilot.Autopilot.parameters_updated, PX4's parameters_updated())."""
    core.autopilot.parameters_updated(mission)


def _nav_param(name: str) -> Callable:
    """The effect of a parameter with no mission field that the autopilot's navigator flies
    with (NavParams: RTL_*, NAV_ACC_RAD, the AUTO modes' MPC_* limits):
    Autopilot.apply_parameter."""
    def effect(core, value) -> None:
        core.autopilot.apply_parameter(name, value)
    return effect


# COM_OBL_RC_ACT: mission.model's table; the plant flies Position (-> Return without RC),
# Return, Land and Hold.
_OBL_RC_ACT = M.COM_OBL_RC_ACT

# The table: one line per parameter (PX4 name, type, mission field, effect[, codec]).
_ENTRIES: tuple[Param, ...] = (
    Param("COM_OF_LOSS_T", REAL32, "plant.offboard_loss_timeout_s", _autopilot),
    Param("COM_OBL_RC_ACT", INT32, "plant.failsafe_action", _autopilot, _OBL_RC_ACT),
    Param("MIS_TAKEOFF_ALT", REAL32, "task.takeoff_altitude_m", _autopilot),
    Param("MPC_LAND_SPEED", REAL32, "plant.land_speed_m_s", _autopilot),
    Param("COM_DISARM_LAND", REAL32, default=2.0),   # sitl_plant.autopilot COM_DISARM_LAND_US
    Param("NAV_RCL_ACT", INT32, default=2),          # RC loss: Return (PX4 default; no RC here)
    Param("NAV_DLL_ACT", INT32, default=0),          # data link loss: disabled (PX4 default)
    Param("SYS_HITL", INT32, default=0),
    Param("MAV_SYS_ID", INT32, default=1),
    Param("MAV_COMP_ID", INT32, default=1),
)


def _px4_entries() -> tuple[Param, ...]:
    """Every [px4] mission key as the PX4 parameter of the same name (the autopilot re-reads
    them; MPC_THR_HOVER is read by the offboard's model, the plant's rate loop ignores it)."""
    out = []
    for f in dataclasses.fields(M.Px4):
        kind = INT32 if isinstance(f.default, int) and not isinstance(f.default, bool) else REAL32
        out.append(Param(f.name, kind, f"px4.{f.name}", _autopilot))
    return tuple(out)


def _px4_family_entries(taken) -> tuple[Param, ...]:
    """PX4 main's RTL_*, EKF2_*, CA_* and MPC_* parameters (px4_defaults.DEFAULTS, PX4 SITL's
    values) not in the table already: the navigator's act on it (`_nav_param`), the CA_*
    geometry reads the plant's own airframe (ParamTable), the rest is stored and read back."""
    from ..navigator import NavParams
    from .px4_defaults import DEFAULTS
    nav = {f.name for f in dataclasses.fields(NavParams)}
    return tuple(Param(name, kind, effect=_nav_param(name) if name in nav else None,
                       default=value)
                 for name, (kind, value) in DEFAULTS.items() if name not in taken)


def table() -> tuple[Param, ...]:
    """The whole table: the entries above, the [px4] keys, then PX4's families (no name
    twice)."""
    seen: set[str] = set()
    out = []
    first = _ENTRIES + _px4_entries()
    for p in first + _px4_family_entries({q.name for q in first}):
        if p.name in seen or len(p.name) > 16:
            raise AssertionError(f"parameter table: {p.name!r} twice or longer than 16")
        seen.add(p.name)
        out.append(p)
    return tuple(out)


TABLE = table()


class ParamTable:
    """The parameters of one running plant: values read from (and written into) its mission.

    `get(name)` / `index(name)` / `value(i)` read; `set(name, value)` validates the value the
    way the mission file would be, returns (ok, error text or None), and on success keeps the
    new mission and calls the entry's effect on `core`."""

    def __init__(self, mission, core=None, entries: tuple[Param, ...] = TABLE):
        self.mission = mission
        self.core = core
        self.entries = entries
        self.by_name = {p.name: i for i, p in enumerate(entries)}
        self._store: dict[str, float] = {p.name: p.default for p in entries if not p.field}
        # the CA_* geometry of the plant's airframe, not SIH's (mission.airframe)
        from aerotool.mission.airframe import px4_airframe_params
        for name, v in px4_airframe_params(mission).items():
            if name.startswith("CA_") and name in self._store:
                self._store[name] = v

    def __len__(self) -> int:
        return len(self.entries)

    def value(self, i: int):
        """The PX4 value of entry i (int for INT32, float for REAL32)."""
        p = self.entries[i]
        if not p.field:
            v = self._store[p.name]
        else:
            sec, key = p.field.split(".")
            v = getattr(getattr(self.mission, M._ATTR.get(sec, sec)), key)
            if p.codec is not None:
                v = p.codec[v]
        return int(v) if p.type == INT32 else float(v)

    def get(self, name: str):
        return self.value(self.by_name[name])

    def set(self, name: str, value: float) -> tuple[bool, str | None]:
        """Set `name` to the PX4 value `value` (validated like the mission file)."""
        i = self.by_name[name]
        p = self.entries[i]
        if p.type == INT32:
            if not (isinstance(value, int) or (math.isfinite(value) and value == int(value))):
                return False, f"{name}: expected an integer, got {value!r}"
            value = int(value)
        elif not math.isfinite(value):
            return False, f"{name}: expected a finite number, got {value!r}"
        if not p.field:
            self._store[name] = value
            if p.effect is not None and self.core is not None:
                p.effect(self.core, value)
            return True, None
        sec, key = p.field.split(".")
        attr = M._ATTR.get(sec, sec)
        v: Any = value
        if p.codec is not None:
            back = {code: mv for mv, code in p.codec.items()}
            if value not in back:
                return False, (f"{name}: expected one of "
                               f"{', '.join(f'{c} ({m})' for m, c in p.codec.items())}, got {value}")
            v = back[value]
        f = {fl.name: fl for fl in dataclasses.fields(type(getattr(self.mission, attr)))}[key]
        if isinstance(f.default, float):
            v = float(v)
        try:
            v = M._convert(f"{name} ([{sec}] {key})", f, v)
            new = self.mission.replace(sec, **{key: v})
            _check_runtime(new, name)
        except M.MissionError as e:
            return False, str(e)
        self.mission = new
        if p.effect is not None and self.core is not None:
            p.effect(self.core, new)
        return True, None

    def hash(self) -> int:
        """The value of "_HASH_CHECK": CRC32 over every name and value (PX4's param_hash_check
        hashes names and values of the used parameters the same way, with its own CRC)."""
        crc = 0
        for i, p in enumerate(self.entries):
            crc = zlib.crc32(p.name.encode(), crc)
            crc = zlib.crc32(_value_bytes(p.type, self.value(i)), crc)
        return crc


def _check_runtime(mission, name: str) -> None:
    """Rules the running plant needs beyond the mission file's."""
    if name == "IMU_GYRO_RATEMAX" and mission.plant.physics_rate_hz % mission.px4.IMU_GYRO_RATEMAX:
        raise M.MissionError(f"IMU_GYRO_RATEMAX: expected a divisor of [plant] physics_rate_hz = "
                             f"{mission.plant.physics_rate_hz}, got {mission.px4.IMU_GYRO_RATEMAX}")


def _value_bytes(ptype: int, value) -> bytes:
    if ptype == REAL32:
        return struct.pack("<f", value)
    return struct.pack("<I" if ptype == UINT32 else "<i", int(value))


def float_field(ptype: int, value) -> float:
    """What PARAM_VALUE.param_value carries: the float, or an integer's bytes as a float
    (PARAM_ENCODE_BYTEWISE, as PX4 sends INT32 and UINT32)."""
    if ptype == REAL32:
        return float(value)
    return struct.unpack("<f", _value_bytes(ptype, value))[0]


def from_float_field(ptype: int, fval: float):
    """PARAM_SET.param_value -> the value (the inverse of `float_field`)."""
    if ptype == REAL32:
        return fval
    raw = struct.pack("<f", fval)
    return struct.unpack("<I" if ptype == UINT32 else "<i", raw)[0]


def _name_of(pid) -> str:
    if isinstance(pid, (bytes, bytearray)):
        pid = pid.decode("ascii", errors="replace")
    return pid.split("\x00")[0][:16]


class Parameters:
    """PlantServer's parameter protocol (a mixin; the table is `self.params`, a ParamTable)."""

    def _to_us(self, msg) -> bool:
        return (getattr(msg, "target_system", self.sysid) in (0, self.sysid)
                and getattr(msg, "target_component", 1) in (0, 1))

    def _param_value(self, i: int):
        p = self.params.entries[i]
        return self.mod.MAVLink_param_value_message(
            p.name.encode(), float_field(p.type, self.params.value(i)), p.type,
            len(self.params), i)

    def _hash_value(self):
        return self.mod.MAVLink_param_value_message(
            HASH_PARAM.encode(), float_field(UINT32, self.params.hash()), UINT32,
            len(self.params), 65535)

    def _param_error(self, lk, msg, name: str, index: int, error: int) -> None:
        """PARAM_ERROR to the asker. PX4's send_error fills param_index only for an index
        request (>= 0) and param_id only otherwise, leaving the other field uninitialised (PX4
        SIH answered an unknown name with index 7684 once, -1 another time): the plant sends -1
        with a name (MAVLink: "-1 if the param ID field should be used") and "" with an index."""
        self._queue(lk, self.mod.MAVLink_param_error_message(
            msg.get_srcSystem(), msg.get_srcComponent(), name.encode(), index, error))

    def _on_param_list(self, lk, msg=None) -> None:
        if msg is not None and not self._to_us(msg):
            return
        self._queue(lk, self._hash_value())   # PX4: the hash first when no list is under way
        for i in range(len(self.params)):
            self._queue(lk, self._param_value(i))

    def _on_param_read(self, lk, msg) -> None:
        if not self._to_us(msg):
            return
        idx = msg.param_index
        if idx < 0:
            name = _name_of(msg.param_id)
            if name == HASH_PARAM:
                self._queue(lk, self._hash_value())
            elif name in self.params.by_name:
                self._queue(lk, self._param_value(self.params.by_name[name]))
            else:
                self._param_error(lk, msg, name, -1, MAV_PARAM_ERROR_DOES_NOT_EXIST)
        elif idx < len(self.params):
            self._queue(lk, self._param_value(idx))
        else:
            self._param_error(lk, msg, "", idx, MAV_PARAM_ERROR_DOES_NOT_EXIST)

    def _on_param_set(self, lk, msg) -> None:
        if not self._to_us(msg):
            return
        name = _name_of(msg.param_id)
        if name == HASH_PARAM:          # the GCS has the parameters cached: stop sending;
            self._param_error(lk, msg, name, -1, MAV_PARAM_ERROR_READ_ONLY)   # PX4: read-only
            return
        # PX4 (mavlink_parameters.cpp handle_message PARAM_SET): unknown name, a type other
        # than INT32 / REAL32, a type other than the parameter's -> PARAM_ERROR with the name
        i = self.params.by_name.get(name)
        if i is None:
            self._param_error(lk, msg, name, -1, MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        p = self.params.entries[i]
        if msg.param_type not in (INT32, REAL32):
            self._param_error(lk, msg, name, -1, MAV_PARAM_ERROR_TYPE_UNSUPPORTED)
            return
        if msg.param_type != p.type:
            self._param_error(lk, msg, name, -1, MAV_PARAM_ERROR_TYPE_MISMATCH)
            return
        old = self.params.value(i)
        new = from_float_field(p.type, msg.param_value)
        ok, text = self.params.set(name, new)
        t_ns = self.core.t_us * 1000
        if not ok:
            self._param_error(lk, msg, name, i, MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE)
            if self.recorder is not None:
                self.recorder.event(t_ns, "warning", "param", f"param {name} refused: {text}")
        else:
            now = self.params.value(i)
            self.mission = self.params.mission
            if self.recorder is not None and now != old:
                self.recorder.event(t_ns, "info", "param", f"param {name}: {old:g} -> {now:g}")
        for other in self.links:           # PX4 answers on the link that asked; every GCS
            if other is lk or ok:          # sees a change (QGC / MAVProxy follow it)
                self._queue(other, self._param_value(i))
