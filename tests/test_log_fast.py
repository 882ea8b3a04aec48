"""wirelog.log's message paths: record, record_json (pre-encoded) and the old `fast` flag (now
ignored: every message goes through mcap's public Writer.add_message since issue 13) give the
same bytes, and the zstd chunks read back with the official reader and ours."""

from __future__ import annotations

import math
import random

import orjson
from mcap.reader import make_reader

from wirelog.log import LogWriter, encode, read_log, run_metadata


def _messages(n, seed=3):
    rng = random.Random(seed)
    topics = ["/truth", "/offboard/status", "/mavlink/out/ODOMETRY",
              "/mavlink/in/SET_ATTITUDE_TARGET"]
    out = []
    for k in range(n):
        topic = rng.choice(topics)
        t = k * 4_000_000 + rng.randrange(-3_000_000, 3_000_000)   # not in time order
        msg = {"t_s": t * 1e-9, "x": [rng.random() for _ in range(rng.randrange(1, 40))],
               "nan": math.nan, "flag": rng.random() < 0.5}
        out.append((topic, max(t, 0), msg))
    return out


def _write(path, msgs, fast, as_json=False):
    w = LogWriter(path, metadata=run_metadata("wall", 1, "lockstep", commit="abc"),
                  attachments={"mission.toml": "[mission]\nname = 'x'\n"}, source="plant",
                  fast=fast)
    for k, (topic, t, m) in enumerate(msgs):
        if as_json:
            w.record_json(topic, t, encode(m))
        else:
            w.record(topic, t, m)
        if k % 5000 == 0:
            w.event(t, "info", "mode", f"step {k}")
        if k == 20_000:
            w.flush()
    w.close()
    return path.read_bytes()


def test_fast_writer_is_byte_identical_to_the_official_one(tmp_path):
    msgs = _messages(60_000)                      # several 1 MB chunks and log-time flushes
    official = _write(tmp_path / "a.mcap", msgs, fast=False)
    fast = _write(tmp_path / "b.mcap", msgs, fast=True)
    by_json = _write(tmp_path / "c.mcap", msgs, fast=True, as_json=True)
    assert fast == official and by_json == official


def test_the_file_reads_back_with_the_official_reader_and_ours(tmp_path):
    msgs = _messages(5_000, seed=9)
    _write(tmp_path / "r.mcap", msgs, fast=True)
    with open(tmp_path / "r.mcap", "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        got = [(c.topic, m.log_time, m.data) for _s, c, m in reader.iter_messages(
            log_time_order=False)]
    assert summary.statistics.message_count == len(got) == len(msgs) + 1   # + one event
    want = [(topic, t, encode(m)) for topic, t, m in msgs]
    assert [g for g in got if g[0] != "/events"] == want            # file order = write order
    ours = [m for m in read_log(tmp_path / "r.mcap") if m.topic != "/events"]
    assert not read_log(tmp_path / "r.mcap").truncated
    assert [(m.topic, m.t_ns, orjson.dumps(m.message)) for m in ours] == want
