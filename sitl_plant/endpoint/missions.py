"""The plant's mission protocol (PX4's MavlinkMissionManager, mavlink_mission.cpp).

`MissionManager`: the protocol state machine, pure (`handle`, `tick` return the messages to
send); `Missions`: PlantServer's mixin around it. Messages, rules, timeouts: docs/DEVNOTES.md
"Parameters, missions and home" and "Where PX4's code corrects WIRE.md".
"""

from __future__ import annotations

from aerotool.wire import px4

from ..core import Event
from ..navigator import (
    FRAME_GLOBAL, FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT,
    GLOBAL_FRAMES, MAV_MISSION_ACCEPTED, MAV_MISSION_ERROR, MAV_MISSION_INVALID,
    MAV_MISSION_NO_SPACE, MAV_MISSION_OPERATION_CANCELLED, MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_RALLY,
    MAV_MISSION_UNSUPPORTED, MAX_COUNT, RELATIVE_FRAMES, MissionItem, check_item, int32_of,
    mission_crc32,
)

__all__ = ["MissionManager", "Missions", "MISSION_MESSAGES", "RETRY_TIMEOUT_US",
           "PROTOCOL_TIMEOUT_US", "STATE_IDLE", "STATE_SENDLIST", "STATE_GETLIST"]

STATE_IDLE, STATE_SENDLIST, STATE_GETLIST = 0, 1, 2
RETRY_TIMEOUT_US = 500_000          # MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT
PROTOCOL_TIMEOUT_US = 5_000_000     # MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT
SLOW_INTERVAL_US = 1_000_000        # _slow_rate_limiter: MISSION_CURRENT at 1 Hz
REACHED_REPEATS = 10
UINT16_MAX = 65535
MAV_COMP_ID_MISSIONPLANNER = 190

# MISSION_STATE
MISSION_STATE_UNKNOWN, MISSION_STATE_NOT_STARTED = 0, 2
MISSION_STATE_ACTIVE, MISSION_STATE_PAUSED, MISSION_STATE_COMPLETE = 3, 4, 5

# message ids (common.xml)
MISSION_MESSAGES = {39: "mission_item", 40: "mission_request", 41: "mission_set_current",
                    43: "mission_request_list", 44: "mission_count", 45: "mission_clear_all",
                    47: "mission_ack", 51: "mission_request_int", 73: "mission_item_int"}

SEV_CRITICAL, SEV_INFO = 2, 6


class MissionManager:
    """PX4's mission protocol state machine over the navigator's mission (see the module doc)."""

    def __init__(self, navigator, sysid: int = px4.PLANT_SYSID, compid: int = px4.PLANT_COMPID):
        self.nav = navigator
        self.sysid, self.compid = sysid, compid
        self.state = STATE_IDLE
        self.mission_type = MAV_MISSION_TYPE_MISSION
        self.int_mode = True
        self.transfer_in_progress = False
        self.partner = (0, 0)
        self.transfer_seq = 0
        self.transfer_count = 0
        self.transfer_items: list[MissionItem] = []
        self.transfer_current = -1
        self.transfer_crc = 0
        self.time_last_recv: int | None = None
        self.time_last_sent: int | None = None
        self.stored = {MAV_MISSION_TYPE_FENCE: [], MAV_MISSION_TYPE_RALLY: []}
        self.crc = {MAV_MISSION_TYPE_FENCE: 0, MAV_MISSION_TYPE_RALLY: 0}
        self.texts: list[tuple[int, str]] = []
        # MavlinkMissionManager::send's memory
        self.current_seq = navigator.seq_current
        self.last_reached = -1
        self.reached_sent = 0
        self.seen_result = navigator.result_seq
        self.next_slow_us = 0

    # ------------------------------------------------------------------ helpers
    def _items(self, mission_type: int) -> list:
        if mission_type == MAV_MISSION_TYPE_MISSION:
            return self.nav.items
        return self.stored.get(mission_type, [])

    def _count(self, mission_type: int) -> int:
        return len(self._items(mission_type))

    def _crc(self, mission_type: int) -> int:
        if mission_type == MAV_MISSION_TYPE_MISSION:
            return self.nav.mission_crc
        return self.crc.get(mission_type, 0)

    def _ack(self, sysid: int, compid: int, code: int) -> tuple:
        return ("reply", "mission_ack", dict(target_system=sysid, target_component=compid,
                                             type=code, mission_type=self.mission_type))

    def _text(self, text: str, severity: int = SEV_CRITICAL) -> None:
        self.texts.append((severity, text))

    def _request(self, t_us: int, where: str = "reply") -> tuple:
        self.time_last_sent = t_us
        name = "mission_request_int" if self.int_mode else "mission_request"
        return (where, name, dict(target_system=self.partner[0], target_component=self.partner[1],
                                  seq=self.transfer_seq, mission_type=self.mission_type))

    def _for_us(self, f: dict) -> bool:
        """CHECK_SYSID_COMPID_MISSION."""
        return (f.get("target_system") == self.sysid
                and f.get("target_component") in (self.compid, MAV_COMP_ID_MISSIONPLANNER, 0))

    def _set_stored(self, mission_type: int, items: list, current: int, crc: int) -> None:
        if mission_type == MAV_MISSION_TYPE_MISSION:
            self.nav.set_mission(items, current, crc)
        else:
            self.stored[mission_type] = list(items)
            self.crc[mission_type] = crc

    # ------------------------------------------------------------------ receiving
    def handle(self, t_us: int, msg_type: str, f: dict, src: tuple) -> list:
        """One received mission message (name as pymavlink's get_type(), its fields) from
        src = (sysid, compid) -> messages to send."""
        if not self._for_us(f):
            return []
        if msg_type in ("MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_INT",
                        "MISSION_REQUEST"):
            # the _INT or the float variant: the transfer answers in the kind it was asked in
            self.int_mode = msg_type.endswith("_INT")
        h = {"MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item,
             "MISSION_ITEM": self._on_item, "MISSION_REQUEST_INT": self._on_request,
             "MISSION_REQUEST": self._on_request, "MISSION_REQUEST_LIST": self._on_request_list,
             "MISSION_ACK": self._on_ack, "MISSION_CLEAR_ALL": self._on_clear_all,
             "MISSION_SET_CURRENT": self._on_set_current}.get(msg_type)
        return [] if h is None else h(t_us, f, src)

    def _on_count(self, t_us, f, src) -> list:
        count, mtype = int(f["count"]), int(f.get("mission_type", 0))
        if self.state == STATE_IDLE:
            self.time_last_recv = t_us
            if self.transfer_in_progress:
                return [self._ack(src[0], src[1], MAV_MISSION_ERROR)]
            self.transfer_in_progress = True
            self.partner = src
            self.mission_type = mtype
            self.transfer_crc = 0
            if mtype not in MAX_COUNT:
                self.transfer_in_progress = False
                return [self._ack(src[0], src[1], MAV_MISSION_INVALID)]
            if count > MAX_COUNT[mtype]:
                self.transfer_in_progress = False
                return [self._ack(src[0], src[1], MAV_MISSION_NO_SPACE)]
            if count == 0:                          # an empty upload clears the list
                self._set_stored(mtype, [], -1, 0)
                self.transfer_in_progress = False
                return [self._ack(src[0], src[1], MAV_MISSION_ACCEPTED)]
            self.state = STATE_GETLIST
            self.transfer_seq = 0
            self.transfer_count = count
            self.transfer_items = []
            self.transfer_current = -1
        elif self.state == STATE_GETLIST:
            self.time_last_recv = t_us
            if src != self.partner:
                return [self._ack(src[0], src[1], MAV_MISSION_ERROR)]
            if self.transfer_seq != 0:              # 0: our first request was lost; ask again
                self._text("WPM: REJ. CMD: Busy")
                return [self._ack(self.partner[0], self.partner[1], MAV_MISSION_ERROR)]
        else:
            self._text("WPM: IGN MISSION_COUNT: Busy")
            return [self._ack(src[0], src[1], MAV_MISSION_ERROR)]
        return [self._request(t_us)]

    def _on_item(self, t_us, f, src) -> list:
        if src != self.partner:
            self._text("REJ. MIS ITEM: partner id mismatch")
            return []
        seq, mtype = int(f["seq"]), int(f.get("mission_type", 0))
        if mtype != self.mission_type:
            return [self._ack(src[0], src[1], MAV_MISSION_ERROR)]
        if self.state == STATE_GETLIST:
            self.time_last_recv = t_us
            if seq != self.transfer_seq:            # not the expected one: ignore it
                return []
        elif self.state == STATE_IDLE:
            if self.transfer_seq == seq + 1:        # the last item again: our ACK was lost
                return [self._ack(src[0], src[1], MAV_MISSION_ACCEPTED)]
            self._text("IGN MISSION_ITEM: No transfer")
            return [self._ack(src[0], src[1], MAV_MISSION_ERROR)]
        else:
            self._text("IGN MISSION_ITEM: Busy")
            return [self._ack(src[0], src[1], MAV_MISSION_ERROR)]
        frame = int(f["frame"])
        x, y = f["x"], f["y"]
        if self.int_mode and frame in GLOBAL_FRAMES:
            x, y = x * 1e-7, y * 1e-7
        if frame in GLOBAL_FRAMES:                  # stored as PX4 does: lat / lon, relative or not
            frame = FRAME_GLOBAL_RELATIVE_ALT if frame in RELATIVE_FRAMES else FRAME_GLOBAL
        item = MissionItem(seq, frame, int(f["command"]), int(f["current"]),
                           int(f["autocontinue"]), float(f["param1"]), float(f["param2"]),
                           float(f["param3"]), float(f["param4"]), float(x), float(y),
                           float(f["z"]), mtype)
        code = check_item(item)
        if code != MAV_MISSION_ACCEPTED:
            if code != MAV_MISSION_ERROR:
                self._text("IGN MISSION_ITEM: Invalid item")
            self.state = STATE_IDLE
            self.transfer_in_progress = False
            return [self._ack(src[0], src[1], code)]
        self.transfer_items.append(item)
        if item.current:
            self.transfer_current = seq
        self.transfer_seq = seq + 1
        if self.transfer_seq == self.transfer_count:
            crc = mission_crc32(self.transfer_items, self.int_mode)
            self.transfer_crc = crc
            if crc != self._crc(mtype) or self._count(mtype) != self.transfer_count:
                self._set_stored(mtype, self.transfer_items, self.transfer_current, crc)
            self.state = STATE_IDLE
            self.transfer_in_progress = False
            return [self._ack(src[0], src[1], MAV_MISSION_ACCEPTED)]
        return [self._request(t_us)]

    def _on_request(self, t_us, f, src) -> list:
        if src != self.partner:
            self._text("WPM: REJ. CMD: partner id mismatch")
            return []
        if self.state == STATE_IDLE:                # no transfer: silently ignored (PX4)
            return []
        if self.state != STATE_SENDLIST:
            self._text("WPM: REJ. CMD: Busy")
            return []
        seq, mtype = int(f["seq"]), int(f.get("mission_type", 0))
        if mtype != self.mission_type:
            return []
        self.time_last_recv = t_us
        if seq == self.transfer_seq and self.transfer_seq < self.transfer_count:
            self.transfer_seq += 1
        elif seq != self.transfer_seq - 1:          # neither the next nor the last one again
            self.state = STATE_IDLE
            self._text("WPM: REJ. CMD: Req. WP was unexpected")
            return [self._ack(src[0], src[1], MAV_MISSION_ERROR)]
        items = self._items(mtype)
        if not 0 <= seq < len(items):
            self.state = STATE_IDLE
            self._text("WPM: REJ. CMD: Req. WP was unexpected")
            return [self._ack(src[0], src[1], MAV_MISSION_ERROR)]
        self.time_last_sent = t_us
        return [("reply", *self._item_message(items[seq], src))]

    def _item_message(self, it: MissionItem, dst: tuple) -> tuple:
        """format_mavlink_mission_item: global frames as the INT variants in int mode."""
        frame, x, y = it.frame, it.x, it.y
        if frame in GLOBAL_FRAMES:
            rel = frame in RELATIVE_FRAMES
            if self.int_mode:
                frame = FRAME_GLOBAL_RELATIVE_ALT_INT if rel else FRAME_GLOBAL_INT
                x, y = int32_of(x * 1e7), int32_of(y * 1e7)
            else:
                frame = FRAME_GLOBAL_RELATIVE_ALT if rel else FRAME_GLOBAL
        elif self.int_mode:
            x, y = int32_of(x), int32_of(y)
        current = 1 if (it.mission_type == MAV_MISSION_TYPE_MISSION
                        and it.seq == self.nav.seq_current) else 0
        name = "mission_item_int" if self.int_mode else "mission_item"
        return name, dict(target_system=dst[0], target_component=dst[1], seq=it.seq, frame=frame,
                          command=it.command, current=current, autocontinue=it.autocontinue,
                          param1=it.param1, param2=it.param2, param3=it.param3,
                          param4=it.param4, x=x, y=y, z=it.z, mission_type=it.mission_type)

    def _on_request_list(self, t_us, f, src) -> list:
        mtype = int(f.get("mission_type", 0))
        if self.transfer_seq == self._count(self.mission_type) and self.state == STATE_SENDLIST:
            self.state = STATE_IDLE                 # all sent, the client's ACK was lost
        if self.state == STATE_IDLE or (self.state == STATE_SENDLIST
                                        and mtype == self.mission_type and src == self.partner):
            self.time_last_recv = t_us
            self.state = STATE_SENDLIST
            self.mission_type = mtype
            self.transfer_seq = 0
            self.transfer_count = self._count(mtype)
            self.partner = src
            self.time_last_sent = t_us
            return [("reply", "mission_count", dict(target_system=src[0], target_component=src[1],
                                                    count=self.transfer_count,
                                                    mission_type=mtype))]
        self._text("Mission download request ignored, already active", SEV_INFO)
        return []

    def _on_ack(self, t_us, f, src) -> list:
        if src != self.partner:
            self._text("REJ. WP CMD: partner id mismatch")
            return []
        mtype, code = int(f.get("mission_type", 0)), int(f["type"])
        if self.state == STATE_SENDLIST and mtype == self.mission_type:
            self.time_last_recv = t_us
            self.state = STATE_IDLE                 # accepted, cancelled or not: done
        elif self.state == STATE_GETLIST:
            if code == MAV_MISSION_UNSUPPORTED:     # the client wants the other item kind
                self.int_mode = not self.int_mode
                return [self._request(t_us)]
            if code == MAV_MISSION_OPERATION_CANCELLED:
                self.state = STATE_IDLE
                self.transfer_in_progress = False
        return []

    def _on_clear_all(self, t_us, f, src) -> list:
        if self.state != STATE_IDLE:
            self._text("WPM: IGN CLEAR CMD: Busy")
            return []
        self.time_last_recv = t_us
        mtype = int(f.get("mission_type", 0))
        self.mission_type = mtype
        types = ((MAV_MISSION_TYPE_MISSION, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY)
                 if mtype == MAV_MISSION_TYPE_ALL else (mtype,))
        for t in types:
            if t in MAX_COUNT:
                self._set_stored(t, [], -1, 0)
        return [self._ack(src[0], src[1], MAV_MISSION_ACCEPTED)]

    def _on_set_current(self, t_us, f, src) -> list:
        if self.state != STATE_IDLE:
            self._text("WPM: IGN WP CURR CMD: Busy")
            return []
        self.time_last_recv = t_us
        if not self.nav.set_current(int(f["seq"])):
            self._text("WPM: WP CURR CMD: Not in list")
        return []

    # ------------------------------------------------------------------ sending
    def mission_state(self, mode: str) -> int:
        """MavlinkMissionManager::get_mission_state."""
        nav = self.nav
        if not nav.items:
            return MISSION_STATE_UNKNOWN
        if nav.finished:
            return MISSION_STATE_COMPLETE
        if nav.seq_reached < 0 and mode != "MISSION":
            return MISSION_STATE_NOT_STARTED
        if mode == "MISSION":
            return MISSION_STATE_ACTIVE
        if mode == "HOLD":
            return MISSION_STATE_PAUSED
        return MISSION_STATE_UNKNOWN

    def _current(self, mode: str) -> tuple:
        n = len(self.nav.items)
        return ("all", "mission_current", dict(seq=self.current_seq,
                                               total=n if n > 0 else UINT16_MAX,
                                               mission_state=self.mission_state(mode),
                                               mission_mode=0))

    def tick(self, t_us: int, mode: str) -> list:
        """MavlinkMissionManager::send once per control period: MISSION_CURRENT /
        MISSION_ITEM_REACHED on a mission-result change or at 1 Hz, and the transfer timeouts."""
        out = []
        nav = self.nav
        if nav.result_seq != self.seen_result:
            self.seen_result = nav.result_seq
            if self.current_seq != nav.seq_current:
                self.current_seq = nav.seq_current
                if nav.items:
                    out.append(self._current(mode))
            if self.last_reached != nav.seq_reached:
                self.last_reached = nav.seq_reached
                self.reached_sent = 0
                if nav.items and self.last_reached >= 0:
                    out.append(("all", "mission_item_reached", dict(seq=self.last_reached)))
        elif t_us >= self.next_slow_us:
            self.next_slow_us = t_us + SLOW_INTERVAL_US
            out.append(self._current(mode))
            if nav.items and self.current_seq >= 0 and self.last_reached >= 0 \
                    and self.reached_sent < REACHED_REPEATS:
                out.append(("all", "mission_item_reached", dict(seq=self.last_reached)))
                self.reached_sent += 1
        if (self.state == STATE_GETLIST and self.time_last_sent is not None
                and t_us - self.time_last_sent > RETRY_TIMEOUT_US):
            out.append(self._request(t_us, "partner"))
        elif (self.state != STATE_IDLE and self.time_last_recv is not None
              and t_us - self.time_last_recv > PROTOCOL_TIMEOUT_US):
            self._text("Operation timeout")
            self.state = STATE_IDLE
            self.transfer_in_progress = False
        elif self.state == STATE_IDLE:
            self.time_last_sent = None
            self.time_last_recv = None
        return out


def _fields(msg) -> dict:
    return {k: getattr(msg, k) for k in msg.get_fieldnames()}


class Missions:
    """PlantServer's mission protocol (a mixin): one MissionManager for both links (PX4's
    transfer lock is shared by its mavlink instances); replies go to the link a request came on,
    retries to the transfer partner's link, MISSION_CURRENT / _ITEM_REACHED to every link."""

    def _mission_manager(self) -> MissionManager:
        mm = getattr(self, "_missions", None)
        if mm is None:
            mm = self._missions = MissionManager(self.core.navigator, sysid=self.sysid)
            self._mission_link = None
        return mm

    def _on_mission(self, lk, msg) -> None:
        mm = self._mission_manager()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        out = mm.handle(self.core.t_us, msg.get_type(), _fields(msg), src)
        if mm.state != STATE_IDLE:
            self._mission_link = lk
        self._mission_send(out, lk)

    def _mission_tick(self) -> None:
        mm = self._mission_manager()
        home = getattr(self, "home", None)      # commander's home (endpoint/home.py), when there
        if home is not None and home.valid:
            mm.nav.home_ned_m = tuple(map(float, home.ned_m))
        self._mission_send(mm.tick(self.core.t_us, self.core.autopilot.mode), None)

    def _mission_send(self, out: list, lk) -> None:
        mm = self._missions
        for sev, text in mm.texts:
            self._emit(Event(self.core.t_us, sev, text, "mission"))
        mm.texts.clear()
        for where, name, fields in out:
            msg = getattr(self.mod, f"MAVLink_{name}_message")(**fields)
            if where == "all":
                for other in self.links:
                    self._queue(other, msg)
            else:
                dest = lk if where == "reply" and lk is not None else self._mission_link
                if dest is not None:
                    self._queue(dest, msg)
