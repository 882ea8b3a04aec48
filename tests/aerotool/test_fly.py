"""`aerotool fly` end to end: two OS processes on loopback, MAVLink UDP, lockstep, one MCAP, review.

One real run of the default mission is shared by the tests of this module (it takes a few seconds).
"""

import json
import subprocess
import sys

import jsonschema
import pytest

from aerotool.runlog.log import read_log

CLI = [sys.executable, "-m", "aerotool.cli"]


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("fly")
    log = d / "wall.mcap"
    r = subprocess.run(CLI + ["fly", "--log", str(log), "--quiet"], cwd=d, capture_output=True,
                       text=True, timeout=300)
    return r, log


@pytest.mark.flight
def test_fly_default_mission_exits_0_and_writes_one_log(default_run):
    r, log = default_run
    assert r.returncode == 0, r.stderr
    assert log.exists()
    assert not any(p.name.endswith(".parts") for p in log.parent.iterdir())  # parts merged away
    assert "Traceback" not in r.stderr


def test_log_holds_the_documented_topics_and_validates(default_run):
    """Read with the official mcap reader; every channel's own JSON schema validates its messages."""
    from mcap.reader import make_reader

    _, log = default_run
    counts, checked, validators = {}, {}, {}
    with open(log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        attachments = [a.name for a in reader.iter_attachments()]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages():
            topic = channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            if counts[topic] % 97 == 1:   # a spread of every channel's messages
                if topic not in validators:
                    validators[topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
                validators[topic].validate(json.loads(message.data))
                checked[topic] = checked.get(topic, 0) + 1
    assert summary is not None and summary.statistics.message_count == sum(counts.values())
    for topic in ("/truth", "/offboard/status", "/events", "/mavlink/out/ODOMETRY",
                  "/mavlink/out/TOOL_WRENCH", "/mavlink/out/HEARTBEAT",
                  "/mavlink/in/SET_ATTITUDE_TARGET", "/mavlink/in/COMMAND_LONG"):
        assert counts.get(topic, 0) > 0, f"{topic} missing; topics: {sorted(counts)}"
    assert any(t.startswith("/tf") for t in counts) and any("scene" in t for t in counts)
    # lockstep: one /truth and one /offboard/status per control period
    assert abs(counts["/truth"] - counts["/offboard/status"]) <= 2
    assert "mission.toml" in attachments
    assert metadata.get("run", {}).get("mode") == "lockstep"
    assert set(checked) == set(counts)
    assert not read_log(log).truncated


def test_summary_meets_the_offboard_issue_numbers(default_run):
    _, log = default_run
    r = subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["completed"] and s["verdict"] == "PASS", s["reasons"]
    assert s["force"]["rms_error_pct"] <= 2.0
    assert abs(s["force"]["mean_n"] - s["force"]["desired_n"]) < 0.05
    assert s["tangential"]["rms_error_m"] <= 0.005
    assert s["contact"]["contact_losses"] == 0
    assert s["contact"]["switches_to_force"] >= 1
    assert s["log_complete"] is True


def test_the_land_request_comes_after_an_attitude_setpoint_of_the_step(default_run):
    """The offboard asks for AUTO.LAND right after a SET_ATTITUDE_TARGET with an attitude (type_mask
    7: rates ignored) of the same control step, carrying that step's rate setpoint's thrust and
    the vehicle's attitude, and ahead of the rate setpoint (PX4 stays in rate control): real PX4's
    mc_att_control otherwise flies the ground's zero thrust for ~8 ms at the switch (the hard
    landings through PX4, docs/DEVNOTES.md). Then a soft touch-down (PX4's MPC_LAND_SPEED 0.7)."""
    from mcap.reader import make_reader

    _, log = default_run
    seq, truth = [], []
    with open(log, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(
                topics=["/mavlink/in/SET_ATTITUDE_TARGET", "/mavlink/in/COMMAND_LONG", "/truth"]):
            d = json.loads(msg.data)
            if ch.topic == "/truth":
                truth.append((d["t_s"], d["quaternion_wxyz"], d["velocity_ned_m_s"][2],
                              d["ground_force_ned_n"][2]))
            else:
                seq.append((ch.topic.rsplit("/", 1)[1], msg.log_time, d))
    lands = [i for i, (k, _, d) in enumerate(seq)
             if k == "COMMAND_LONG" and d["command"] == 176 and (d["param2"], d["param3"]) == (4, 6)]
    assert lands, "no DO_SET_MODE AUTO.LAND in the log"
    i = lands[0]
    (k2, t2, att), (k1, t1, rates) = seq[i - 2], seq[i - 1]
    assert k2 == k1 == "SET_ATTITUDE_TARGET" and att["type_mask"] == 7, seq[i - 3:i + 1]
    assert rates["type_mask"] == 128 and att["time_boot_ms"] == rates["time_boot_ms"]
    assert t2 == t1 == seq[i][1]                       # one control step
    assert abs(att["thrust"] - rates["thrust"]) < 1e-6 and 0.3 < att["thrust"] < 0.5   # hover
    t_s = t1 * 1e-9
    q = min(truth, key=lambda r: abs(r[0] - t_s))[1]
    dot = abs(sum(a * b for a, b in zip(att["q"], q)))
    assert dot > 0.9999, (att["q"], q)                 # within ~1.6 deg of the true attitude
    handovers = sum(1 for k, _, d in seq if k == "SET_ATTITUDE_TARGET" and d["type_mask"] == 7)
    assert handovers == len(lands)                     # one per request, none elsewhere
    after = [r for r in truth if r[0] > t_s]
    touch = next(j for j, r in enumerate(after) if r[3] != 0.0)
    assert 0.3 < after[touch - 1][2] < 1.0             # touch-down speed, m/s (PX4 0.7)


def test_review_of_a_truncated_log_says_so(default_run, tmp_path):
    _, log = default_run
    data = log.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    r = subprocess.run(CLI + ["review", str(cut), "--json"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["log_complete"] is False and s["cut_short"]
    full = json.loads(subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True,
                                     text=True, timeout=120).stdout)
    assert 0 < s["duration_s"] < full["duration_s"]


def test_fly_with_an_unknown_mission_key_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nforce_desird_n = 3.0\n")
    r = subprocess.run(CLI + ["fly", str(bad), "--quiet"], cwd=tmp_path, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "force_desird_n" in lines[0] and str(bad) in lines[0]
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "logs").exists() or not any((tmp_path / "logs").iterdir())
