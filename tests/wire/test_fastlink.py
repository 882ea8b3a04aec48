"""wire.fastlink against pymavlink, message by message, and the shells' fast paths against their
pymavlink paths (the plant endpoint's receive, the offboard client's receive)."""

from __future__ import annotations

import inspect
import math
import random

import select
import socket

import orjson
import pytest

from aerotool.mission.model import G_M_S2, default_mission_path, load_mission
from aerotool.wire import dialect, px4
from aerotool.wire.fastlink import Codec, plain_dict, split

mod = dialect.module()
codec = Codec(mod)


def _value(rng, ftype, n):
    base = ftype.replace("_t", "").replace("_mavlink_version", "")

    def one():
        if base == "float":
            return rng.choice([rng.uniform(-1e3, 1e3), 0.0, math.nan, 1.5, -0.0])
        if base == "double":
            return rng.uniform(-1e6, 1e6)
        if base.startswith("uint"):
            return rng.randrange(0, 2 ** int(base[4:]))
        b = int(base[3:])
        return rng.randrange(-2 ** (b - 1), 2 ** (b - 1))

    if ftype == "char":
        return bytes(rng.choice(b"abcXYZ_") for _ in range(rng.randrange(0, n + 1)))
    if n:
        vals = [one() for _ in range(n)]
        return vals if rng.random() < 0.5 else tuple(vals)
    return one()


def _args(rng, cls, required_only=False):
    alen = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args = [_value(rng, t, alen[f]) for f, t in zip(cls.fieldnames, cls.fieldtypes)]
    if required_only:
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        args = args[:sum(1 for p in params if p.default is inspect.Parameter.empty)]
    return args


def _j(d):
    return orjson.dumps(d)       # NaN -> null: compares NaNs too


@pytest.mark.parametrize("required_only", [False, True], ids=["all-fields", "required-only"])
def test_every_message_frames_records_and_decodes_like_pymavlink(required_only):
    rng = random.Random(5)
    n = 0
    for mid, cls in sorted(mod.mavlink_map.items()):
        for _ in range(6):
            args = _args(rng, cls, required_only)
            msg = cls(*args)
            mav = mod.MAVLink(None, srcSystem=rng.randrange(256), srcComponent=rng.randrange(256))
            mav.seq = rng.randrange(256)
            want = msg.pack(mav)
            sp = codec.spec(cls)
            got = codec.frame(sp.payload(args), mid, sp.extra, mav.seq, mav.srcSystem,
                              mav.srcComponent)
            assert got == want, cls.msgname
            assert _j(sp.record(args)) == _j(plain_dict(msg)), cls.msgname
            packets = split(want)
            assert packets is not None and len(packets) == 1 and packets[0][0] == mid
            assert packets[0][4] == want and codec.check(want, sp.extra)
            bad = bytearray(want)
            bad[-1] ^= 0x5A
            assert not codec.check(bytes(bad), sp.extra)
            if sp.decode is not None:
                parser = mod.MAVLink(None)
                parser.robust_parsing = True
                ref = parser.parse_buffer(want)[0]
                assert _j(sp.decode(packets[0][3])) == _j(plain_dict(ref)), cls.msgname
            n += 1
    assert n >= 6 * 200


def test_split_takes_clean_datagrams_only():
    mav = mod.MAVLink(None, srcSystem=1, srcComponent=1)
    a = mod.MAVLink_heartbeat_message(2, 12, 1, 0, 3, 3).pack(mav)
    b = mod.MAVLink_tool_wrench_message(4000, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)).pack(mav)
    both = split(a + b)
    assert [p[0] for p in both] == [0, 60150] and both[1][4] == b
    assert split(a + b[:-3]) is None                 # truncated
    assert split(b"\x00garbage" + a) is None        # garbage
    signed = bytearray(a)
    signed[2] = 1                                   # the signed flag
    assert split(bytes(signed)) is None
    assert split(b"\xfe" + a[1:]) is None           # not MAVLink 2
    assert split(b"") == []


def _bundle(t_us, mav):
    nan = [math.nan] + [0.0] * 20
    msgs = [mod.MAVLink_heartbeat_message(2, 12, 157, 0x00060000, 4, 3),
            mod.MAVLink_extended_sys_state_message(0, 2),
            mod.MAVLink_tool_wrench_message(t_us, (0.1, -0.2, 0.3), (0.01, 0.02, 0.03)),
            mod.MAVLink_highres_imu_message(t_us, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0, 0, 0,
                                            1013.0, 0, 1.2, 20.0, 0x3F, 0),
            mod.MAVLink_statustext_message(6, b"Mode changed to Offboard", 0, 0),
            mod.MAVLink_odometry_message(t_us, 1, 12, 0.1, 0.2, -1.3, (0.999, 0.01, 0.02, 0.03),
                                         0.0, 0.1, 0.0, 0.01, 0.02, 0.0, nan, nan, 0, 8, 100)]
    out = []
    for m in msgs:
        out.append(m.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return b"".join(out)


def test_offboard_client_fast_receive_equals_the_pymavlink_path():
    from aerotool.offboard.client import OffboardClient

    base = load_mission(default_mission_path())
    clients = [OffboardClient(base, connect=f"udpin:127.0.0.1:{port}") for port in (14991, 14992)]
    clients[1].fast = False
    try:
        mav = mod.MAVLink(None, srcSystem=1, srcComponent=1)
        data = [_bundle(4000 * k, mav) for k in range(1, 4)]
        corrupt = bytearray(data[1])
        corrupt[-1] ^= 0x11                          # a bad ODOMETRY CRC
        data[1] = bytes(corrupt)
        for c in clients:
            for d in data:
                c._receive(d)
        a, b = clients[0].link, clients[1].link
        assert tuple(a.odometry) == (b.odometry.time_usec, b.odometry.x, b.odometry.y,
                                     b.odometry.z, tuple(b.odometry.q), b.odometry.vx,
                                     b.odometry.vy, b.odometry.vz, b.odometry.rollspeed,
                                     b.odometry.pitchspeed, b.odometry.yawspeed)
        assert (a.wrench_time_us, a.force_frd_n, a.torque_frd_nm, a.armed, a.mode, a.landed,
                a.statustexts) == (b.wrench_time_us, b.force_frd_n, b.torque_frd_nm, b.armed,
                                   b.mode, b.landed, b.statustexts)
        ca, cb = dict(clients[0].counters), dict(clients[1].counters)
        assert cb.pop("datagrams_pymavlink") == 3 and ca.pop("datagrams_pymavlink") == 0
        assert ca == cb and ca["bad_packets"] == 1
    finally:
        for c in clients:
            c.close()


def test_plant_endpoint_fast_receive_equals_the_pymavlink_path():
    """A setpoint datagram through the fast path and through pymavlink: same core state, same
    counters, same log records."""
    from aerotool.sitl_plant.endpoint import PlantServer

    m = load_mission(default_mission_path()).replace("plant", start="hover",
                                                      start_position_ned_m=(0.0, 0.0, -1.5))
    hover = m.vehicle.mass_kg * G_M_S2 / m.vehicle.max_thrust_n

    class Rec:
        def __init__(self):
            self.items = []

        def record(self, topic, t_ns, message):
            self.items.append((topic, t_ns, orjson.dumps(message)))

        def event(self, *a):
            self.items.append(a)

    results = []
    for k, fast in enumerate((True, False)):
        rec = Rec()
        srv = PlantServer(m, instance=170, lockstep=True, recorder=rec)   # one after the other
        srv.api.fast = fast
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            mav = mod.MAVLink(None, srcSystem=1, srcComponent=191)
            for step in range(3):
                sp = mod.MAVLink_set_attitude_target_message(      # to the plant's sysid
                    srv.core.t_us // 1000, px4.sitl_sysid(170), 1, 128, [1.0, 0.0, 0.0, 0.0],
                    0.01 * step, -0.02,
                    0.0, hover)
                hb = mod.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)
                data = sp.pack(mav) + hb.pack(mav)
                out.sendto(data, ("127.0.0.1", 14580 + 170))
                select.select([srv.api.sock], [], [], 1.0)
                srv._receive(srv.api)
                assert srv._go
                srv._go = False
                srv._stepped = True
                srv._step()
            results.append((srv.core.truth(), srv.all_counters,
                            [i for i in rec.items if i[0].startswith("/mavlink/in")]))
        finally:
            out.close()
            srv.close()
    assert results[0] == results[1]
    assert len(results[0][2]) == 6
