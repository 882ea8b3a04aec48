"""The MCAP log layer (runlog.log, runlog.schemas, runlog.scene) against docs/LOG.md."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import synthlog  # noqa: E402

from aerotool.runlog import scene  # noqa: E402
from aerotool.runlog.log import (LogError, LogReader, LogWriter, encode, merge, read_log,  # noqa: E402
                         repair, run_metadata)
from aerotool.runlog.schemas import (OFFBOARD_STATUS_FIELDS, TRUTH_FIELDS, mavlink_schema,  # noqa: E402
                             schema_for_topic)

LOG_MD_TRUTH = ("t_s", "position_ned_m", "velocity_ned_m_s", "quaternion_wxyz",
                "body_rates_frd_rad_s", "tool_tip_ned_m", "tool_tip_velocity_ned_m_s",
                "contact_force_ned_n", "h_m", "surface_normal_ned", "in_contact", "collision",
                # issue 14's extension of docs/LOG.md (docs/DEVNOTES.md): the body's and the ground's
                "body_contact_force_ned_n", "ground_force_ned_n", "saturated_steps")
LOG_MD_STATUS = ("t_s", "phase", "law", "force_desired_n", "force_normal_n", "q_l_m", "q_d_m",
                 "nu", "thrust_n", "rates_sp_frd_rad_s")


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    """A complete synthetic run (single file) and its expected values."""
    path = tmp_path_factory.mktemp("synth") / "run.mcap"
    exp = synthlog.write_run(path)
    return path, exp


def _all(path, **kw):
    r = read_log(path, **kw)
    return r, list(r)


# ---------------------------------------------------------------------------------------------
# round trip, schemas, encoding


def test_schema_fields_are_log_md():
    assert TRUTH_FIELDS == LOG_MD_TRUTH
    assert OFFBOARD_STATUS_FIELDS == LOG_MD_STATUS
    assert schema_for_topic("/truth")[0] == "aerotool.Truth"
    assert schema_for_topic("/offboard/status")[0] == "aerotool.OffboardStatus"
    assert schema_for_topic("/events")[0] == "foxglove.Log"
    assert schema_for_topic("/tf")[0] == "foxglove.FrameTransform"
    assert schema_for_topic("/scene")[0] == "foxglove.SceneUpdate"
    assert schema_for_topic("/mavlink/in/SET_ATTITUDE_TARGET")[0] == "mavlink.SET_ATTITUDE_TARGET"
    assert schema_for_topic("/mavlink/out/TOOL_WRENCH")[0] == "mavlink.TOOL_WRENCH"


@pytest.mark.flight
def test_round_trip_every_message_validates(synth):
    path, exp = synth
    r, msgs = _all(path)
    assert not r.truncated and r.problem is None and r.complete_footer
    assert r.profile == ""
    # the official reader sees the same file: summary, channels, encodings
    with open(path, "rb") as f:
        rd = make_reader(f)
        summary = rd.get_summary()
        official = [(c.topic, m.log_time, json.loads(m.data)) for _s, c, m in
                    rd.iter_messages(log_time_order=False)]
        header = rd.get_header()
    assert header.profile == ""
    assert summary.statistics.message_count == len(msgs)
    assert [(m.topic, m.t_ns) for m in msgs] == [(t, lt) for t, lt, _ in official]
    validators = {}
    for ch in summary.channels.values():
        sch = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "json"
        assert sch.encoding == "jsonschema"
        schema = json.loads(sch.data)
        assert schema["title"] == sch.name
        jsonschema.Draft202012Validator.check_schema(schema)
        validators[ch.topic] = (sch.name, jsonschema.Draft202012Validator(schema))
    topics = {m.topic for m in msgs}
    assert {"/truth", "/offboard/status", "/events", "/tf", "/scene",
            "/mavlink/out/ODOMETRY", "/mavlink/in/SET_ATTITUDE_TARGET",
            "/mavlink/out/HEARTBEAT"} <= topics
    # one channel per topic (and direction for MAVLink)
    assert len(summary.channels) == len(topics)
    n_truth = 0
    for m in msgs:
        name, v = validators[m.topic]
        assert m.schema == name
        errors = list(v.iter_errors(m.message))
        assert not errors, (m.topic, m.t_ns, errors[0].message)
        if m.topic == "/truth":
            assert tuple(m.message) == LOG_MD_TRUTH
            n_truth += 1
    assert n_truth == exp["truth_samples"]
    # metadata and attachment of docs/LOG.md
    assert r.attachments["mission.toml"] == synthlog.default_mission_path().read_bytes()
    run = r.metadata["run"]
    assert run["mission"] == "wall" and run["seed"] == "1" and run["mode"] == "lockstep"
    assert run["git_commit"] == "0123456789abcdef" and run["aerotool_version"]
    # a strict schema rejects a field that docs/LOG.md does not have
    truth_v = validators["/truth"][1]
    bad = next(m.message for m in msgs if m.topic == "/truth").copy()
    bad["extra"] = 1
    assert list(truth_v.iter_errors(bad))


def test_nan_and_inf_become_null(tmp_path):
    p = tmp_path / "nan.mcap"
    with LogWriter(p) as w:
        w.record("/truth", 5, {"t_s": float("nan"), "h_m": float("inf"),
                               "position_ned_m": (1.0, float("-inf"), 3.0),
                               "nested": {"a": [float("nan"), {"b": float("nan")}]},
                               "raw": b"\x01\x02"})
    raw = p.read_bytes()
    assert b"NaN" not in raw and b"Infinity" not in raw
    (m,) = list(read_log(p))
    assert m.message == {"t_s": None, "h_m": None, "position_ned_m": [1.0, None, 3.0],
                         "nested": {"a": [None, {"b": None}]}, "raw": [1, 2]}
    assert encode({"x": float("nan"), "y": 0.1}) == b'{"x":null,"y":0.1}'
    # every float survives the round trip exactly
    vals = [0.1, -2.5e-12, 1e22, 123456.789012345, math.pi, -0.0, 5e-324]
    assert json.loads(encode(vals)) == vals


def test_same_records_same_bytes(tmp_path):
    a = synthlog.write_run(tmp_path / "a.mcap", end_k=2400)
    b = synthlog.write_run(tmp_path / "b.mcap", end_k=2400)
    a.pop("paths"), b.pop("paths")
    assert a == b
    da, db = (tmp_path / "a.mcap").read_bytes(), (tmp_path / "b.mcap").read_bytes()
    assert len(da) > 10_000 and da == db
    # and the bytes do depend on the content
    synthlog.write_run(tmp_path / "c.mcap", end_k=2400, force_offset_n=0.06)
    assert (tmp_path / "c.mcap").read_bytes() != da


def test_chunks_flushed_by_log_time(synth):
    path, exp = synth
    r = read_log(path)
    chunks = [it for it in r._items if it[0] == "chunk"]
    # a chunk at the first record, then at least one per second of log time
    assert len(chunks) >= int(exp["duration_s"])
    spans = [(c[3], c[4]) for c in chunks]
    assert all(e - s <= 1_000_000_000 for s, e in spans)
    assert all(spans[i][1] <= spans[i + 1][0] for i in range(len(spans) - 1))


def test_event_levels_and_fields(tmp_path):
    p = tmp_path / "ev.mcap"
    with LogWriter(p, source="offboard") as w:
        for lv in ("debug", "info", "warning", "warn", "error", "fatal", 0, 5):
            w.event(1_500_000_001, lv, "mode", f"level {lv}")
        with pytest.raises(ValueError):
            w.event(0, "loud", "x", "y")
        with pytest.raises(ValueError):
            w.event(0, 9, "x", "y")
    msgs = [m.message for m in read_log(p)]
    assert [m["level"] for m in msgs] == [1, 2, 3, 3, 4, 5, 0, 5]
    assert msgs[0] == {"timestamp": {"sec": 1, "nsec": 500_000_001}, "level": 1,
                       "message": "level debug", "name": "mode", "file": "offboard", "line": 0}


def test_writer_after_close_and_custom_schema(tmp_path):
    p = tmp_path / "c.mcap"
    w = LogWriter(p, metadata=run_metadata("m", 3, "realtime", commit=None, speed=2.0))
    w.register("/my/topic", "aerotool.Mine", {"type": "object",
                                              "properties": {"x": {"type": "number"}}})
    w.record("/my/topic", 1, {"x": 1.0})
    w.record("/other", 2, {"y": 2})
    w.close()
    w.close()
    with pytest.raises(RuntimeError):
        w.record("/my/topic", 3, {"x": 1.0})
    r = read_log(p)
    assert r.channels() == {"/my/topic": "aerotool.Mine", "/other": "aerotool.other"}
    assert r.metadata["run"] == {"mission": "m", "seed": "3", "mode": "realtime",
                                 "aerotool_version": r.metadata["run"]["aerotool_version"],
                                 "git_commit": "", "speed": "2.0"}


def test_mavlink_schema_matches_pymavlink_messages():
    from aerotool.wire import dialect

    mav = dialect.module()
    s = mavlink_schema("ODOMETRY")
    assert s["properties"]["pose_covariance"]["maxItems"] == 21
    assert s["properties"]["q"]["maxItems"] == 4
    assert s["properties"]["time_usec"]["type"] == ["integer", "null"]
    msg = mav.MAVLink_odometry_message(1, 1, 12, 0.1, 0.2, 0.3, [1, 0, 0, 0], 0, 0, 0, 0, 0, 0,
                                       [float("nan")] * 21, [float("nan")] * 21, 0, 0, 100)
    jsonschema.validate(json.loads(encode(msg.to_dict())), s)
    st = mav.MAVLink_statustext_message(6, b"contact", 0, 0)
    jsonschema.validate(json.loads(encode(st)), mavlink_schema("STATUSTEXT"))  # via to_dict
    tw = mavlink_schema("TOOL_WRENCH")
    assert set(tw["properties"]) == {"time_usec", "force", "torque"}
    assert mavlink_schema("NO_SUCH_MESSAGE") == {"title": "mavlink.NO_SUCH_MESSAGE",
                                                 "type": "object"}


# ---------------------------------------------------------------------------------------------
# cut short: killed writer, truncated bytes, damaged chunk, not MCAP

_CHILD = textwrap.dedent("""
    import sys
    from aerotool.runlog.log import LogWriter
    w = LogWriter(sys.argv[1], metadata={"mission": "kill"}, attachments={"mission.toml": "x"})
    k = 0
    while True:
        t = k * 4_000_000
        w.record("/test/counter", t, {"k": k})
        if k % 125 == 124:           # every 0.5 s of log time: report, wait for the parent
            print(t, flush=True)
            if not sys.stdin.readline():
                break
        k += 1
""")


def test_sigkill_loses_at_most_one_second(tmp_path):
    p = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _CHILD, str(p)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    try:
        while True:
            t_reported = int(proc.stdout.readline())
            if t_reported >= 3_300_000_000:
                break
            proc.stdin.write("go\n")
            proc.stdin.flush()
        # the child has recorded up to t_reported and waits on stdin: kill it there
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
        proc.stdin.close()
    r, msgs = _all(p)
    assert r.truncated and "footer" in r.problem
    assert r.metadata["run"]["mission"] == "kill" and r.attachments == {"mission.toml": b"x"}
    ks = [m.message["k"] for m in msgs]
    assert ks == list(range(len(ks)))          # a clean prefix, nothing garbled
    last = msgs[-1].t_ns
    assert t_reported - 1_000_000_000 < last <= t_reported


@pytest.mark.flight
def test_truncated_bytes_read_as_a_prefix(synth):
    path, _exp = synth
    full = list(read_log(path))
    data = Path(path).read_bytes()
    d = Path(path).parent / "cuts"
    d.mkdir(exist_ok=True)
    counts = []
    for frac in (0.0005, 0.01, 0.2, 0.45, 0.7, 0.93, 0.999):
        cut = d / f"cut{frac}.mcap"
        cut.write_bytes(data[:max(8, int(len(data) * frac))])
        r, msgs = _all(cut)
        assert r.truncated and r.problem
        assert msgs == full[:len(msgs)]
        counts.append(len(msgs))
    assert counts == sorted(counts)
    assert counts[0] == 0 and 0 < counts[2] < counts[4] < len(full)
    # cutting just the closing magic still reads every message
    (d / "nomagic.mcap").write_bytes(data[:-8])
    r, msgs = _all(d / "nomagic.mcap")
    assert r.truncated and msgs == full


def test_every_cut_of_a_small_file_is_handled(tmp_path):
    p = tmp_path / "small.mcap"
    with LogWriter(p, attachments={"mission.toml": "a = 1\n"},
                   flush_interval_ns=10_000_000) as w:
        for k in range(12):
            w.record("/x", k * 4_000_000, {"t_s": k * 0.004})
    data = p.read_bytes()
    full = list(read_log(p))
    assert len(full) == 12 and len(read_log(p)._items) >= 4   # several chunks
    cut = tmp_path / "cut.mcap"
    for n in range(len(data)):
        cut.write_bytes(data[:n])
        try:
            r, msgs = _all(cut)
        except LogError as e:
            assert n < 8 and "not an MCAP file" in str(e)
            continue
        assert r.truncated
        assert msgs == full[:len(msgs)]


def test_damaged_chunk_stops_there(synth, tmp_path):
    path, _exp = synth
    full = list(read_log(path))
    r0 = read_log(path)
    chunks = [it for it in r0._items if it[0] == "chunk"]
    at = chunks[5][1] + 200            # a byte inside the 6th chunk's compressed data
    data = bytearray(Path(path).read_bytes())
    data[at] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r, msgs = _all(bad)
    assert r.truncated and "damaged chunk" in r.problem
    assert msgs == full[:len(msgs)] and msgs[-1].t_ns <= chunks[4][4]
    assert len(msgs) > 0


@pytest.mark.parametrize("content, expect", [
    (None, "log file not found"), (b"", "not an MCAP file (empty)"),
    (b"hello, this is text\n" * 10, "not an MCAP file"), ("dir", "got a directory")])
def test_not_an_mcap_file_is_one_line(tmp_path, content, expect):
    p = tmp_path / "x.mcap"
    if content == "dir":
        p.mkdir()
    elif content is not None:
        p.write_bytes(content)
    with pytest.raises(LogError) as e:
        read_log(p)
    msg = str(e.value)
    assert expect in msg and str(p) in msg and "\n" not in msg


# ---------------------------------------------------------------------------------------------
# merge and repair


def _write(path, records, **kw):
    with LogWriter(path, **kw) as w:
        for topic, t, msg in records:
            if topic == "/events":
                w.event(t, "info", msg, msg)
            else:
                w.record(topic, t, msg)


def test_merge_orders_by_log_time_with_stable_ties(tmp_path):
    a, b, out = tmp_path / "plant.mcap", tmp_path / "offboard.mcap", tmp_path / "run.mcap"
    att = {"mission.toml": "[mission]\nname = 'm'\n"}
    _write(a, [("/truth", 0, {"i": "a0"}), ("/truth", 4, {"i": "a1"}),
               ("/events", 4, "a-ev"), ("/truth", 8, {"i": "a2"}), ("/truth", 12, {"i": "a3"})],
           metadata=run_metadata("m", 1, "lockstep"), attachments=att)
    _write(b, [("/offboard/status", 2, {"i": "b0"}), ("/offboard/status", 4, {"i": "b1"}),
               ("/events", 4, "b-ev"), ("/offboard/status", 10, {"i": "b2"})],
           metadata=run_metadata("m", 1, "lockstep"), attachments=att)
    res = merge([a, b], out)
    assert res["messages"] == 9 and res["cut_short"] == []
    r, msgs = _all(out)
    order = [(m.t_ns, m.message.get("i") or m.message.get("message")) for m in msgs]
    assert order == [(0, "a0"), (2, "b0"), (4, "a1"), (4, "a-ev"), (4, "b1"), (4, "b-ev"),
                     (8, "a2"), (10, "b2"), (12, "a3")]
    # the reverse part order breaks the ties the other way
    merge([b, a], tmp_path / "rev.mcap")
    rev = [(m.t_ns, m.message.get("i") or m.message.get("message"))
           for m in read_log(tmp_path / "rev.mcap")]
    assert rev[2:6] == [(4, "b1"), (4, "b-ev"), (4, "a1"), (4, "a-ev")]
    # channels unified by topic, attachments and metadata kept once, merge record
    assert r.channels() == {"/truth": "aerotool.Truth", "/events": "foxglove.Log",
                            "/offboard/status": "aerotool.OffboardStatus"}
    with open(out, "rb") as f:
        s = make_reader(f).get_summary()
    assert len(s.channels) == 3 and len(s.schemas) == 3
    assert [x.name for x in r.attachment_records] == ["mission.toml"]
    assert [n for n, _ in r.metadata_records] == ["run", "merge"]
    mrec = r.metadata["merge"]
    assert json.loads(mrec["parts"]) == ["plant.mcap", "offboard.mcap"]
    assert json.loads(mrec["cut_short"]) == [] and mrec["part:offboard.mcap"] == "complete"
    assert not r.truncated and r.parts_cut_short == []


def test_merge_sorts_a_part_written_out_of_order(tmp_path):
    a, b, out = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "m.mcap"
    # part a logs late events with earlier stamps, across chunk boundaries (10 ms flushes)
    recs = [("/x", t, {"t": t}) for t in range(0, 100_000_000, 1_000_000)]
    recs.insert(50, ("/x", 3_000_000, {"t": 3_000_000, "late": True}))
    recs.insert(80, ("/x", 41_000_000, {"t": 41_000_000, "late": True}))
    _write(a, recs, flush_interval_ns=10_000_000)
    _write(b, [("/y", t, {"t": t}) for t in range(500_000, 100_000_000, 2_000_000)],
           flush_interval_ns=10_000_000)
    merge([a, b], out)
    msgs = list(read_log(out))
    ts = [m.t_ns for m in msgs]
    assert ts == sorted(ts) and len(msgs) == len(recs) + 50
    i = ts.index(3_000_000)
    assert [m.message.get("late", False) for m in msgs[i:i + 2]] == [False, True]


def test_merge_with_a_part_cut_short(tmp_path):
    folder = tmp_path / "parts"
    synthlog.write_run(folder, parts=True, end_k=2500)
    plant, off = folder / "plant.mcap", folder / "offboard.mcap"
    data = off.read_bytes()
    off.write_bytes(data[:len(data) // 2])
    off_prefix = list(read_log(off))
    plant_msgs = list(read_log(plant))
    out = tmp_path / "run.mcap"
    res = merge([plant, off, tmp_path / "missing.mcap"], out)
    assert res["cut_short"] == ["offboard.mcap", "missing.mcap"]
    r, msgs = _all(out)
    assert not r.truncated
    assert r.parts_cut_short == ["offboard.mcap", "missing.mcap"]
    assert r.metadata["merge"]["part:offboard.mcap"].startswith("cut short: cut short inside")
    assert r.metadata["merge"]["part:missing.mcap"].startswith("unreadable:")
    assert len(msgs) == len(plant_msgs) + len(off_prefix)
    key = lambda m: (m.t_ns, m.topic, json.dumps(m.message, sort_keys=True))  # noqa: E731
    assert sorted(msgs, key=key) == sorted(plant_msgs + off_prefix, key=key)
    assert [m.t_ns for m in msgs] == sorted(m.t_ns for m in msgs)
    with pytest.raises(LogError):
        merge([tmp_path / "nope1.mcap", tmp_path / "nope2.mcap"], tmp_path / "x.mcap")


def test_merge_derives_the_3d_scene_from_truth(tmp_path):
    folder = tmp_path / "parts"
    exp = synthlog.write_run(folder, parts=True, extras=False, end_k=1000)
    out = tmp_path / "run.mcap"
    merge(exp["paths"], out)
    r, msgs = _all(out)
    assert r.metadata["merge"]["scene"] == "/tf and /scene derived from /truth at merge"
    truth = {m.t_ns: m.message for m in msgs if m.topic == "/truth"}
    tf = [m for m in msgs if m.topic == "/tf"
          and m.message["child_frame_id"] == "base_link"]
    assert [m.t_ns for m in tf] == list(range(0, 1000 * synthlog.DT_NS + 1, 20_000_000))
    for m in tf:
        t = truth[m.t_ns]
        assert m.message == scene.frame_transform(m.t_ns, t["position_ned_m"],
                                                  t["quaternion_wxyz"])
    scenes = [m for m in msgs if m.topic == "/scene"]
    assert [m.t_ns for m in scenes] == [0, 1_000_000_000, 2_000_000_000, 3_000_000_000,
                                        4_000_000_000]
    views = [m for m in msgs if m.topic == "/tf" and m.message["child_frame_id"] == "world"]
    assert len(views) == 5
    with open(out, "rb") as f:
        s = make_reader(f).get_summary()
    names = {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()}
    assert names["/tf"] == "foxglove.FrameTransform" and names["/scene"] == "foxglove.SceneUpdate"
    for m in tf[:3] + scenes[:2]:
        jsonschema.validate(m.message, schema_for_topic(m.topic)[1])
    ts = [m.t_ns for m in msgs]
    assert ts == sorted(ts)
    merge(exp["paths"], tmp_path / "plain.mcap", derive_scene=False)
    assert {m.topic for m in read_log(tmp_path / "plain.mcap")} == {"/truth", "/offboard/status",
                                                                     "/events"}


def test_repair_writes_a_clean_copy(synth, tmp_path):
    path, _exp = synth
    data = Path(path).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:int(len(data) * 0.6)])
    prefix = list(read_log(cut))
    fixed = tmp_path / "fixed.mcap"
    res = repair(cut, fixed)
    assert res["messages"] == len(prefix) and res["cut_short"] == ["cut.mcap"]
    r, msgs = _all(fixed)
    assert not r.truncated and r.complete_footer
    assert msgs == prefix
    assert r.metadata["repair"]["status"].startswith("cut short:")
    assert r.metadata["run"]["mission"] == "wall" and "mission.toml" in r.attachments
    with open(fixed, "rb") as f:
        rd = make_reader(f)
        assert rd.get_summary().statistics.message_count == len(prefix)
    # in place
    repair(cut, cut)
    assert not read_log(cut).truncated and list(read_log(cut)) == prefix


def test_reader_topic_filter(synth):
    path, exp = synth
    r, msgs = _all(path, topics=["/truth"])
    assert {m.topic for m in msgs} == {"/truth"} and len(msgs) == exp["truth_samples"]


# ---------------------------------------------------------------------------------------------
# Foxglove 3D helpers


def _rot(qd, v):
    """Rotate v by a foxglove {x, y, z, w} quaternion."""
    w, x, y, z = qd["w"], qd["x"], qd["y"], qd["z"]
    r = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
         (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
         (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
    return tuple(sum(r[i][j] * v[j] for j in range(3)) for i in range(3))


def test_frame_transforms():
    q = (0.9, 0.1, -0.3, 0.2)
    ft = scene.frame_transform(1_234_567_890, (1.0, 2.0, -3.0), q)
    assert ft["timestamp"] == {"sec": 1, "nsec": 234_567_890}
    assert (ft["parent_frame_id"], ft["child_frame_id"]) == ("world", "base_link")
    assert ft["translation"] == {"x": 1.0, "y": 2.0, "z": -3.0}
    assert ft["rotation"] == {"x": 0.1, "y": -0.3, "z": 0.2, "w": 0.9}
    v = scene.view_frame_transform(0)
    assert (v["parent_frame_id"], v["child_frame_id"]) == ("map", "world")
    # NED north/east/down become ENU y / x / -z
    for ned, enu in (((1, 0, 0), (0, 1, 0)), ((0, 1, 0), (1, 0, 0)), ((0, 0, 1), (0, 0, -1))):
        assert _rot(v["rotation"], ned) == pytest.approx(enu, abs=1e-12)
    jsonschema.validate(ft, schema_for_topic("/tf")[1])


def test_scene_entities():
    from aerotool.mission.model import parse_mission

    m = parse_mission(synthlog.default_mission_path().read_text(), "wall.toml")
    su = scene.scene_update(m, 5)
    jsonschema.validate(su, schema_for_topic("/scene")[1])
    ents = {e["id"]: e for e in su["entities"]}
    assert set(ents) == {"surface", "ground", "vehicle"}
    wall = ents["surface"]["cubes"][0]
    # the cube's thin axis is the wall normal; its front face is the plane x = 1 (NED)
    assert _rot(wall["pose"]["orientation"], (1, 0, 0)) == pytest.approx((-1, 0, 0), abs=1e-12)
    c = wall["pose"]["position"]
    assert c["x"] - wall["size"]["x"] / 2 == pytest.approx(1.0)
    assert (c["y"], c["z"]) == pytest.approx(tuple(m.task.start_tip_ned_m[1:]))
    veh = ents["vehicle"]
    assert veh["frame_id"] == "base_link" and veh["frame_locked"]
    tool = veh["lines"][1]["points"]
    assert tool[1] == {"x": 0.35, "y": 0.0, "z": -0.3}
    arm_ends = veh["lines"][0]["points"][1::2]
    assert all(math.hypot(p["x"], p["y"]) == pytest.approx(m.vehicle.arm_radius_m)
               for p in arm_ends)
    sph = scene.surface_entity(m.replace("surface", kind="sphere", radius_m=0.4).surface)
    assert sph["spheres"][0]["size"] == {"x": 0.8, "y": 0.8, "z": 0.8}
    cyl = scene.surface_entity(m.replace("surface", kind="cylinder", radius_m=0.5).surface)
    assert cyl["cylinders"][0]["size"]["x"] == 1.0
    arrow = scene.force_arrow_entity(0, (1.0, 0.0, -1.3), (-6.0, 0.0, 0.0))
    a = arrow["arrows"][0]
    assert a["shaft_length"] == pytest.approx(0.3)
    assert _rot(a["pose"]["orientation"], (1, 0, 0)) == pytest.approx((-1, 0, 0), abs=1e-12)
    arrow = scene.force_arrow_entity(0, (0, 0, 0), (0.0, 3.0, 4.0))
    assert _rot(arrow["arrows"][0]["pose"]["orientation"], (1, 0, 0)) == pytest.approx(
        (0, 0.6, 0.8), abs=1e-12)
    for e in (sph, cyl, arrow):
        jsonschema.validate({"deletions": [], "entities": [e]}, schema_for_topic("/scene")[1])


def test_the_run_log_imports_no_plotting():
    out = subprocess.run([sys.executable, "-c", "import sys, aerotool.runlog.log, "
                          "aerotool.runlog.scene; "
                          "print('matplotlib' in sys.modules)"],
                         capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_reader_is_a_log_reader(synth):
    assert isinstance(read_log(synth[0]), LogReader)
