"""runlog.log's writers: our ChunkWriter (the default, `fast=True`) against mcap's official
Writer (`fast=False`, the reference). At the official zstd level (3) the files are byte for byte
the same; at our default level the records decode the same one by one; both read back with the
official reader and ours (issue 13)."""

from __future__ import annotations

import math
import random

import orjson
import pytest
from mcap.reader import make_reader

from aerotool.runlog.log import LogWriter, encode, read_log, run_metadata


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


def _write(path, msgs, fast, as_json=False, zstd_level=None):
    w = LogWriter(path, metadata=run_metadata("wall", 1, "lockstep", commit="abc"),
                  attachments={"mission.toml": "[mission]\nname = 'x'\n"}, source="plant",
                  fast=fast, zstd_level=zstd_level)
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


@pytest.mark.flight
def test_fast_writer_is_byte_identical_to_the_official_one(tmp_path):
    msgs = _messages(60_000)                      # several 1 MB chunks and log-time flushes
    official = _write(tmp_path / "a.mcap", msgs, fast=False)
    fast = _write(tmp_path / "b.mcap", msgs, fast=True, zstd_level=3)
    by_json = _write(tmp_path / "c.mcap", msgs, fast=True, as_json=True, zstd_level=3)
    assert fast == official and by_json == official


def _records(path):
    """Every record of the file with the chunks opened (StreamReader), as comparable tuples; the
    fields that depend on the compressed bytes (chunk / index offsets and sizes, summary
    offsets and CRC) are left out, and said so."""
    from mcap.records import (ChunkIndex, Footer, MessageIndex, Statistics, SummaryOffset)
    from mcap.stream_reader import StreamReader

    out = []
    with open(path, "rb") as f:
        for r in StreamReader(f).records:
            if isinstance(r, ChunkIndex):
                out.append(("ChunkIndex", r.message_start_time, r.message_end_time,
                            r.compression, r.uncompressed_size, sorted(r.message_index_offsets)))
            elif isinstance(r, (SummaryOffset, Footer)):
                out.append((type(r).__name__,))
            elif isinstance(r, Statistics):
                out.append(("Statistics", r.message_count, r.schema_count, r.channel_count,
                            r.attachment_count, r.metadata_count, r.chunk_count,
                            r.message_start_time, r.message_end_time,
                            list(r.channel_message_counts.items())))
            elif isinstance(r, MessageIndex):          # offsets into the uncompressed chunk
                out.append(("MessageIndex", r.channel_id, list(r.records)))
            else:
                out.append(r)                          # dataclass equality: every field
    return out


def test_default_level_decodes_record_by_record_as_the_official(tmp_path):
    from mcap.records import Message

    from aerotool.runlog.writer import ZSTD_LEVEL

    assert ZSTD_LEVEL != 3      # else the byte test above already says it all
    msgs = _messages(30_000, seed=5)
    _write(tmp_path / "a.mcap", msgs, fast=False)
    _write(tmp_path / "b.mcap", msgs, fast=True)
    official, ours = _records(tmp_path / "a.mcap"), _records(tmp_path / "b.mcap")
    assert len(ours) == len(official)
    for k, (a, b) in enumerate(zip(official, ours)):
        assert a == b, f"record {k}: {a!r} != {b!r}"
    assert sum(isinstance(r, Message) for r in ours) == len(msgs) + 6     # + the events
    assert (tmp_path / "a.mcap").read_bytes() != (tmp_path / "b.mcap").read_bytes()


def test_chunk_writer_alone_matches_the_official_writer():
    """The Writer methods merge / repair use, called directly, with channel metadata, an
    attachment and a metadata record in the middle of a chunk, an empty flush, a chunk closed
    by size, a channel that never gets a message."""
    import io

    from mcap.writer import CompressionType, Writer

    from aerotool.runlog.writer import ChunkWriter

    def run(w):
        w.start(profile="", library="test")
        s1 = w.register_schema("a", "jsonschema", b'{"type":"object"}')
        c1 = w.register_channel("/a", "json", s1, {"k": "v", "x": "yz"})
        w.register_channel("/never", "json", s1)
        w.flush()                                               # no message yet: no chunk
        for k in range(3000):
            w.add_message(c1, 5000 - k, b'{"k":%d}' % k * (k % 7 + 1), k, k % 3)
            if k == 1000:
                w.add_attachment(1, 2, "m.toml", "application/toml", b"x = 1\n")
                w.add_metadata("run", {"a": "b"})
                c2 = w.register_channel("/b", "json", w.register_schema("b", "jsonschema",
                                                                         b"{}"))
            if k > 1000 and k % 3 == 0:
                w.add_message(c2, k, b"[]", k)
            if k == 2000:
                w.flush()
        w.finish()

    a, b = io.BytesIO(), io.BytesIO()
    run(Writer(a, chunk_size=4096, compression=CompressionType.ZSTD))
    run(ChunkWriter(b, chunk_size=4096, zstd_level=3))
    assert a.getvalue() == b.getvalue()


@pytest.mark.parametrize("fast", [True, False])
def test_the_file_reads_back_with_the_official_reader_and_ours(tmp_path, fast):
    msgs = _messages(5_000, seed=9)
    _write(tmp_path / "r.mcap", msgs, fast=fast)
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
