"""Small pieces of the offboard shell: connection URLs, signing keys, the peer lock and the
sample order."""

from offboard_link import client_and_packer
import pytest

from aerotool.mission.model import MissionError, parse_mission
from aerotool.offboard.client import parse_connect
from aerotool.wire.signing import load_key


@pytest.mark.parametrize("url, expected", [
    ("udpin:0.0.0.0:14540", ("0.0.0.0", 14540)),
    ("udpin://127.0.0.1:14541", ("127.0.0.1", 14541)),
])
def test_parse_connect(url, expected):
    assert parse_connect(url) == expected


@pytest.mark.parametrize("url", ["tcp:1.2.3.4:5", "udpin:0.0.0.0", "udpin:host:99999", "udpin::14540"])
def test_parse_connect_rejects(url):
    with pytest.raises(ValueError) as e:
        parse_connect(url)
    assert "--connect" in str(e.value)


def test_signing_key_from_mission_relative_path(tmp_path):
    (tmp_path / "k.bin").write_bytes(bytes(range(32)))
    m = parse_mission('[link]\nsigning_key_file = "k.bin"\n', str(tmp_path / "m.toml"))
    assert load_key(None, m) == bytes(range(32))


def test_signing_key_wrong_size_is_one_line(tmp_path):
    (tmp_path / "k.bin").write_bytes(b"short")
    m = parse_mission("", str(tmp_path / "m.toml"))
    with pytest.raises(MissionError) as e:
        load_key(str(tmp_path / "k.bin"), m)
    assert "32-byte" in str(e.value) and "5 bytes" in str(e.value)


def test_no_key_by_default():
    assert load_key(None, parse_mission("")) is None


def test_progress_line_survives_free_flight_and_nan_fields():
    """Found flying on a terminal: in free flight law is None and f_h NaN."""
    import io

    from aerotool.offboard.main import progress_printer

    out = io.StringIO()
    show = progress_printer(out)
    show({"t_s": 0.0, "phase": "preflight", "law": None, "force_normal_n": float("nan"),
          "force_desired_n": None})
    show({"t_s": 1.0, "phase": "force", "law": "force", "force_normal_n": 6.04,
          "force_desired_n": 6.0})
    lines = out.getvalue().split("\r")
    assert "law free" in lines[1] and "f_h =      -" in lines[1]
    assert "f_h =   6.04 N (f_d  6.00)" in lines[2]


def test_offboard_unwritable_log_is_one_line_exit_2(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "offboard", "--log",
                        str(tmp_path / "no" / "such" / "dir" / "x.mcap"), "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "--log" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def _bundle(m, mav, t_us, z=-1.0):
    hb = m.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)
    odo = m.MAVLink_odometry_message(t_us, 1, 12, 0.0, 0.0, z, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0,
                                     0.0, 0.0, 0.0, 0.0, [float("nan")] * 21,
                                     [float("nan")] * 21, 0, 8, 100)
    return hb.pack(mav) + odo.pack(mav)


def test_the_client_locks_onto_the_autopilot_and_ignores_other_senders():
    c, m, plant = client_and_packer()
    try:
        nobody = m.MAVLink(None, srcSystem=42, srcComponent=1)
        c._datagram(m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(nobody), ("127.0.0.1", 1))
        assert c.peer is None                          # not an autopilot: nothing to lock onto
        home = ("127.0.0.1", 9)     # the discard port: the setpoints go nowhere
        c._datagram(_bundle(m, plant, 4000), home)
        assert c.peer == home and c.counters["setpoints_out"] == 1
        c.outbox.clear()
        # a spoofed autopilot from elsewhere: dropped unparsed, the controller never sees it
        c._datagram(_bundle(m, plant, 8000, z=-50.0), ("127.0.0.1", 9999))
        assert c.counters["foreign_datagrams"] == 1
        assert c.link.odometry.time_usec == 4000 and c.counters["setpoints_out"] == 1
        assert c.peer == home
        c._datagram(_bundle(m, plant, 8000), home)
        assert c.counters["setpoints_out"] == 2
    finally:
        c.close()


def test_duplicated_and_reordered_samples_are_answered_once_in_time_order():
    c, m, plant = client_and_packer()
    try:
        home = ("127.0.0.1", 9)     # the discard port: the setpoints go nowhere
        for t_us in (4000, 8000, 8000, 4000, 12000):   # a duplicate, then a late old one
            c._datagram(_bundle(m, plant, t_us), home)
        assert c.counters["setpoints_out"] == 3 and c.link.last_step_t_us == 12000
        assert c.counters["stale_telemetry"] == 2
    finally:
        c.close()


def test_a_stall_of_the_controller_itself_is_not_the_plant_s_silence(monkeypatch):
    """A sample whose answer takes the controller 5 s (a first-use compile on a loaded machine)
    must not read as 'plant lost' when the loop next looks; a plant that then stays silent is
    lost PLANT_LOSS_S after the stall."""
    import aerotool.offboard.client as client_mod

    c, m, plant = client_and_packer()
    clock = [1000.0]
    monkeypatch.setattr(client_mod.time, "monotonic", lambda: clock[0])
    step = c._control_step

    def slow_step():
        step()
        clock[0] += 5.0                     # the controller's own stall
    monkeypatch.setattr(c, "_control_step", slow_step)
    try:
        home = ("127.0.0.1", 9)     # the discard port: the setpoints go nowhere
        c._datagram(_bundle(m, plant, 4000), home)
        assert c.counters["setpoints_out"] == 1
        silent = clock[0] - c.link.last_heard_wall
        assert silent < client_mod.PLANT_LOSS_S          # the stall is not counted
        clock[0] += client_mod.PLANT_LOSS_S + 0.1         # then nothing from the plant
        assert clock[0] - c.link.last_heard_wall > client_mod.PLANT_LOSS_S
    finally:
        c.close()


def test_the_client_takes_the_autopilot_s_system_id_from_its_first_heartbeat():
    """PX4 SITL instance N is system N + 1 (any MAV_SYS_ID on a vehicle): the client takes the
    id from the first autopilot HEARTBEAT (compid 1, not MAV_AUTOPILOT_INVALID), then reads only
    that system and addresses its commands to it (issue 20 item 4)."""
    c, m, _plant = client_and_packer()
    try:
        other = m.MAVLink(None, srcSystem=1, srcComponent=1)
        ap8 = m.MAVLink(None, srcSystem=8, srcComponent=1)
        gcs = m.MAVLink(None, srcSystem=3, srcComponent=1)
        # a non-autopilot HEARTBEAT (MAV_AUTOPILOT_INVALID) names nobody
        c._receive(m.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(gcs))
        assert c.autopilot_sysid is None
        c._receive(_bundle(m, ap8, 10_000))
        assert c.autopilot_sysid == 8 and c.link.odometry.time_usec == 10_000
        c._receive(_bundle(m, other, 20_000))
        assert c.link.odometry.time_usec == 10_000          # system 1 is not our autopilot
        c._command(400, (1.0,), "arm")
        sent = [x for raw in c.outbox for x in (m.MAVLink(None).parse_buffer(raw) or [])]
        assert [(x.target_system, x.target_component) for x in sent] == [(8, 1)]
    finally:
        c.close()
