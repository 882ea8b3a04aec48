"""Malformed MAVLink input, generated with hypothesis, into the plant's and the offboard's inputs.

At least 100 000 packets each: random bytes, truncated packets, bad CRCs, wrong lengths, and
well-formed messages with out-of-range fields (NaN/inf, absurd thrust and rates, unknown
commands). Neither side may crash, the plant's heartbeat goes on, no invalid setpoint is acted on,
and what was dropped is counted.
"""

import math
import random
import socket
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aerotool.mission.model import default_mission_path, load_mission
from aerotool.wire import dialect, px4

mav_mod = dialect.module()
BASE = load_mission(default_mission_path())
PACKETS_PER_EXAMPLE = 400
EXAMPLES = 250                         # x 400 = 100 000 packets per side
PLANT_SYSID = [1]
"""The system id of the plant under fuzz (its fixture sets it: instance N is system N + 1), so the
drawn setpoints addressed to "plant" reach its validation, not only the broadcast ones."""

WEIRD = st.sampled_from([math.nan, math.inf, -math.inf, 1e38, -1e38, 0.0, -0.0, 1e-45, 2.0,
                         -1.0, 150.0, 3.0e9])
FLOATS = st.one_of(st.floats(width=32, allow_nan=True, allow_infinity=True), WEIRD)


def _packer():
    mav = mav_mod.MAVLink(None, srcSystem=1, srcComponent=191)
    return mav


def _well_formed(draw, mav):
    """A packed message of a type the plant or the offboard reads, with hostile field values."""
    kind = draw(st.sampled_from(["setpoint", "command", "odometry", "wrench", "heartbeat",
                                 "statustext", "ack", "timesync", "param", "interval"]))
    f = lambda: draw(FLOATS)
    if kind == "setpoint":
        target = draw(st.sampled_from([0, 1, 2, "plant", "plant"]))
        m = mav_mod.MAVLink_set_attitude_target_message(
            draw(st.integers(0, 2**32 - 1)), PLANT_SYSID[0] if target == "plant" else target, 1,
            draw(st.sampled_from([128, 0, 7, 255, 71])), [f(), f(), f(), f()], f(), f(), f(), f())
    elif kind == "command":
        m = mav_mod.MAVLink_command_long_message(
            1, draw(st.sampled_from([0, 1])), draw(st.sampled_from([400, 176, 511, 512, 520, 21,
                                                                    22, 0, 65535, 246])),
            draw(st.integers(0, 255)), f(), f(), f(), f(), f(), f(), f())
    elif kind == "odometry":
        m = mav_mod.MAVLink_odometry_message(
            draw(st.integers(0, 2**64 - 1)), 1, 8, f(), f(), f(), [f(), f(), f(), f()], f(), f(),
            f(), f(), f(), f(), [f()] * 21, [f()] * 21, 0, 0, 0)
    elif kind == "wrench":
        m = mav_mod.MAVLink_tool_wrench_message(draw(st.integers(0, 2**64 - 1)),
                                                [f(), f(), f()], [f(), f(), f()])
    elif kind == "heartbeat":
        m = mav_mod.MAVLink_heartbeat_message(draw(st.integers(0, 255)), 12,
                                              draw(st.integers(0, 255)),
                                              draw(st.integers(0, 2**32 - 1)),
                                              draw(st.integers(0, 255)), 3)
    elif kind == "statustext":
        m = mav_mod.MAVLink_statustext_message(draw(st.integers(0, 255)),
                                               bytes(draw(st.binary(max_size=50))).ljust(50, b"\0"))
    elif kind == "ack":
        m = mav_mod.MAVLink_command_ack_message(draw(st.integers(0, 65535)),
                                                draw(st.integers(0, 255)))
    elif kind == "timesync":
        m = mav_mod.MAVLink_timesync_message(draw(st.integers(-2**63, 2**63 - 1)),
                                             draw(st.integers(-2**63, 2**63 - 1)))
    elif kind == "param":
        m = mav_mod.MAVLink_param_request_read_message(1, 1, b"X" * 16, draw(st.integers(-32768, 32767)))
    else:
        m = mav_mod.MAVLink_command_long_message(1, 1, 511, 0, f(), f(), 0, 0, 0, 0, 0)
    return m.pack(mav)


def _mutate(raw: bytes, rng: random.Random) -> bytes:
    """One hostile variant of a packet: truncated, a flipped byte (bad CRC), a wrong length byte,
    or left alone."""
    b = bytearray(raw)
    k = rng.randrange(4)
    if k == 0 and len(b) > 1:
        return bytes(b[: rng.randrange(1, len(b))])
    if k == 1:
        i = rng.randrange(len(b))
        b[i] ^= rng.randrange(1, 256)
        return bytes(b)
    if k == 2 and len(b) > 1:
        b[1] = (b[1] + rng.randrange(1, 256)) % 256
        return bytes(b)
    return bytes(b)


@st.composite
def datagram(draw):
    """PACKETS_PER_EXAMPLE packets: hypothesis draws the well-formed hostile messages and random
    byte strings; a seeded mutator (drawn seed) spreads truncations, bad CRCs and wrong lengths
    over them, so 100 000 packets cost a few hundred examples."""
    mav = _packer()
    base = [_well_formed(draw, mav) for _ in range(draw(st.integers(4, 12)))]
    base += draw(st.lists(st.binary(min_size=1, max_size=120), min_size=1, max_size=4))
    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    return [_mutate(rng.choice(base), rng) for _ in range(PACKETS_PER_EXAMPLE)]


FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=list(HealthCheck))


@pytest.fixture(scope="module")
def plant():
    """A plant server in OFFBOARD, driven synchronously: we send, it receives, it steps."""
    from aerotool.sitl_plant.endpoint import PlantServer

    m = BASE.replace("plant", start="hover", start_position_ned_m=(0.0, 0.0, -1.0))
    n = px4.free_instance(61, 361, 7)
    srv = PlantServer(m, instance=n, lockstep=False)
    PLANT_SYSID[0] = srv.sysid
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.bind(("127.0.0.1", px4.CLIENT_API_PORT + n))
    client.setblocking(False)
    core = srv.core
    hover = m.vehicle.mass_kg * 9.81 / m.vehicle.max_thrust_n
    for _ in range(300):                       # 1.2 s of a valid stream, then OFFBOARD
        core.setpoint(0.0, 0.0, 0.0, hover, core.t_us // 1000)
        srv._step()
    res, _ = core.command(176, (1.0, 6.0, 0.0))
    assert res == 0 and core.telemetry().mode == "OFFBOARD"
    state = {"srv": srv, "client": client, "plant_addr": ("127.0.0.1", px4.PLANT_API_PORT + n),
             "heartbeats": 0, "sent": 0, "hover": hover, "known_bad": 0}
    yield state
    srv.close()
    client.close()


def _drain_heartbeats(state):
    parser = mav_mod.MAVLink(None)
    parser.robust_parsing = True
    while True:
        try:
            data, _ = state["client"].recvfrom(65535)
        except BlockingIOError:
            return
        for msg in parser.parse_buffer(data) or []:
            if msg.get_type() == "HEARTBEAT":
                state["heartbeats"] += 1


@pytest.mark.flight
@FUZZ
@given(packets=datagram())
def test_plant_survives_malformed_input(plant, packets):
    srv, core = plant["srv"], plant["srv"].core
    hover = plant["hover"]
    # a valid setpoint first, so the vehicle keeps flying and OFFBOARD is kept
    core.setpoint(0.0, 0.0, 0.0, hover, core.t_us // 1000)
    plant["client"].sendto(b"".join(packets), plant["plant_addr"])
    srv._receive(srv.api)
    plant["sent"] += len(packets)
    # and one intact setpoint that must be refused (the fuzz's own share of those varies with
    # what Hypothesis draws, and its float draws depend on the modules loaded before it)
    bad = mav_mod.MAVLink_set_attitude_target_message(
        core.t_us // 1000, srv.sysid, 1, 128, [1.0, 0.0, 0.0, 0.0], 150.0, 0.0, 0.0, math.nan)
    rejected = srv.all_counters["setpoints_rejected"]
    plant["client"].sendto(bad.pack(_packer()), plant["plant_addr"])
    srv._receive(srv.api)
    assert srv.all_counters["setpoints_rejected"] == rejected + 1
    plant["known_bad"] += 1
    ap = core.autopilot
    # nothing invalid was taken as the setpoint in force
    for v in (*ap.wd_end, ap.setpoint_norm):
        assert math.isfinite(v)
    assert 0.0 <= ap.setpoint_norm <= 1.0 and max(abs(v) for v in ap.wd_end) <= 100.0
    srv._step()
    _drain_heartbeats(plant)
    pos = core.physics.pos
    assert all(math.isfinite(v) for v in pos)


@pytest.mark.flight
def test_plant_fuzz_totals(plant):
    """After the fuzz: 100 000 packets went in, garbage was counted, the heartbeat went on."""
    srv = plant["srv"]
    c = srv.all_counters
    assert plant["sent"] >= 100_000
    assert c["garbage"] > 1000
    assert plant["known_bad"] == EXAMPLES and c["setpoints_rejected"] > plant["known_bad"]
    # one HEARTBEAT per simulated second at least: EXAMPLES steps of 4 ms
    assert plant["heartbeats"] >= int(EXAMPLES * 0.004) - 1 and plant["heartbeats"] > 0


@pytest.fixture(scope="module")
def offboard():
    from aerotool.offboard.client import OffboardClient

    n = px4.free_instance(83, 383, 7)
    client = OffboardClient(BASE, connect=f"udpin:127.0.0.1:{px4.CLIENT_API_PORT + n}")
    client.peer = ("127.0.0.1", px4.PLANT_API_PORT + n)   # where its setpoints go (nobody there)
    # the autopilot's HEARTBEAT first: the client takes its system id from it and reads nothing
    # before it (PX4 SITL instance N is system N + 1)
    hb = mav_mod.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(
        mav_mod.MAVLink(None, srcSystem=1, srcComponent=1))
    for msg in client.mav.parse_buffer(hb) or []:
        client._handle(msg)
    assert client.autopilot_sysid == 1
    state = {"client": client, "sent": 0, "steps": 0}
    yield state
    client.close()


SANE = st.floats(-5.0, 5.0, allow_nan=False, width=32)


@pytest.mark.flight
@FUZZ
@given(packets=datagram(), state=st.lists(SANE, min_size=13, max_size=13))
def test_offboard_survives_malformed_input(offboard, packets, state):
    c = offboard["client"]
    # the hostile packets, then one valid (if odd: any attitude, rates, position) ODOMETRY
    offboard["t_us"] = offboard.get("t_us", 0) + 4000
    q = state[3:7]
    qn = math.sqrt(sum(v * v for v in q)) or 1.0
    odo = mav_mod.MAVLink_odometry_message(
        offboard["t_us"], 1, 8, state[0], state[1], state[2], [v / qn for v in q] if qn > 1e-3
        else [1.0, 0, 0, 0], state[7], state[8], state[9], state[10], state[11], state[12],
        [math.nan] * 21, [math.nan] * 21, 0, 0, 0)
    packets = packets + [odo.pack(_packer())]
    msgs = c.mav.parse_buffer(b"".join(packets)) or []
    c.mav.buf = bytearray()
    c.mav.buf_index = 0
    c.mav.expected_length = 8
    offboard["sent"] += len(packets)
    for msg in msgs:
        c._handle(msg)
    if c.link.odometry is not None and int(c.link.odometry.time_usec) != c.link.last_step_t_us:
        c._control_step()
        offboard["steps"] += 1
        out = mav_mod.MAVLink(None)
        sent = out.parse_buffer(b"".join(c.outbox)) or []
        for m in sent:
            if m.get_type() == "SET_ATTITUDE_TARGET":
                vals = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust)
                assert all(math.isfinite(v) for v in vals)
                assert 0.0 <= m.thrust <= 1.0
        c.outbox.clear()


@pytest.mark.flight
def test_offboard_fuzz_totals(offboard):
    c = offboard["client"]
    assert offboard["sent"] >= 100_000
    assert c.counters["bad_packets"] > 1000
    assert offboard["steps"] > 50
    assert c.counters["bad_telemetry"] > 10
