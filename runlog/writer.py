"""Writing the run log (docs/LOG.md): `LogWriter`, one process's MCAP file, and the helpers around it.

Records are written by `ChunkWriter`, our own MCAP writer built on mcap's public record classes
(`mcap.records`, `mcap.opcode`, `mcap.data_stream.RecordBuilder`) with the official
`mcap.writer.Writer`'s methods; the official Writer stays as the reference (`fast=False`, and
the byte-for-byte test in tests/runlog/test_log_fast.py). Nothing in the library is patched or reached
into. Messages are JSON encoded once with orjson (`encode`); the chunk in progress is flushed
at least every `flush_interval_ns` of log time. Not thread-safe.
"""

from __future__ import annotations

import os
import struct
import subprocess
import zlib
from pathlib import Path
from typing import Any

import mcap
import orjson
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd,
                          Footer, Header, Metadata, MetadataIndex, Schema, Statistics,
                          SummaryOffset)
from mcap.writer import CompressionType, Writer

from .schemas import LOG_LEVELS, schema_for_topic

__all__ = [
    "LogWriter", "ChunkWriter", "RawWriter", "ZSTD_LEVEL", "LogError", "run_metadata",
    "git_commit", "aerotool_version", "encode", "open_log_file", "event_message",
]

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
CHUNK_SIZE = 1 << 20
MCAP0_MAGIC = b"\x89MCAP0\r\n"
ZSTD_LEVEL = 1       # ChunkWriter's default chunk compression (measured: benchmarks/log_bench.py)
_OPTS = orjson.OPT_SERIALIZE_NUMPY


class LogError(Exception):
    """A log file cannot be used. `str(err)` is one line for the user."""


def _default(obj: Any) -> Any:
    if isinstance(obj, (bytes, bytearray, memoryview)):
        return list(bytes(obj))
    to_dict = getattr(obj, "to_dict", None)  # a pymavlink message
    if to_dict is not None:
        return to_dict()
    raise TypeError(f"cannot log a {type(obj).__name__}")


def encode(message: Any) -> bytes:
    """The JSON bytes the log stores for a message (non-finite numbers -> null)."""
    return orjson.dumps(message, default=_default, option=_OPTS)


def aerotool_version() -> str:
    """The installed aerotool version (without importing the top-level package)."""
    try:
        from importlib.metadata import version

        return version("aerotool")
    except Exception:  # noqa: BLE001 - not installed: still log
        return "unknown"


def git_commit(path: str | os.PathLike | None = None) -> str | None:
    """The git commit (HEAD) of the checkout holding `path` (default: this package), or None.
    Read-only (`git rev-parse HEAD`)."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                             text=True, timeout=5, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha if out.returncode == 0 and sha else None


def run_metadata(mission: str, seed: int | None, mode: str, *, version: str | None = None,
                 commit: str | None = None, **extra: Any) -> dict[str, dict[str, str]]:
    """The `run` metadata record of docs/LOG.md: mission name, seed, mode (lockstep | realtime),
    aerotool version, git commit ("" when unknown), plus any extra keys."""
    rec = {"mission": mission, "seed": "" if seed is None else str(seed), "mode": mode,
           "aerotool_version": version or aerotool_version(), "git_commit": commit or ""}
    rec.update({k: _meta_str(v) for k, v in extra.items()})
    return {"run": rec}


def _meta_str(v: Any) -> str:
    if isinstance(v, str):
        return v
    if v is None:
        return ""
    return orjson.dumps(v, default=_default, option=_OPTS).decode()


def _metadata_records(metadata: dict | None) -> list[tuple[str, dict[str, str]]]:
    if not metadata:
        return []
    if all(isinstance(v, dict) for v in metadata.values()):
        recs = metadata
    else:
        recs = {"run": metadata}
    return [(str(name), {str(k): _meta_str(v) for k, v in rec.items()})
            for name, rec in recs.items()]


def _media_type(name: str) -> str:
    ext = name.rsplit(".", 1)[-1].lower() if "." in name else ""
    return {"toml": "application/toml", "json": "application/json", "txt": "text/plain",
            "md": "text/markdown", "xml": "application/xml"}.get(ext, "application/octet-stream")


def _library() -> str:
    return f"aerotool {aerotool_version()}; mcap-python {mcap.__version__}"


def open_log_file(path: str | os.PathLike):
    """Open a log file for writing (binary); LogError (one line) when it cannot be."""
    try:
        return open(path, "wb")  # noqa: SIM115 - closed by the writer
    except OSError as e:
        raise LogError(f"{path}: cannot write the log: {e.strerror or e}") from None


def event_message(t_ns: int, level: str | int, name: str, text: str, source: str = "") -> dict:
    """The foxglove.Log dict of /events (LogWriter.event); ValueError for an unknown level."""
    if isinstance(level, str):
        try:
            lv = LOG_LEVELS[level.lower()]
        except KeyError:
            raise ValueError(f"unknown log level {level!r}; expected one of "
                             f"{', '.join(LOG_LEVELS)}") from None
    else:
        lv = int(level)
        if not 0 <= lv <= 5:
            raise ValueError(f"log level {level} out of 0..5")
    t_ns = int(t_ns)
    return {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
            "level": lv, "message": str(text), "name": str(name), "file": source, "line": 0}


# -- our chunk writer on mcap's public record classes (issue 13)

_MSG_HEAD = struct.Struct("<BQHIQQ").pack     # opcode, record length, channel, seq, log, publish
_MSG_FIXED = 2 + 4 + 8 + 8                    # the Message record's fields before its data
_REC_HEAD = 9                                 # opcode + record length
MESSAGE_OVERHEAD = _REC_HEAD + _MSG_FIXED     # a Message record's bytes besides its data


def _record_bytes(record) -> bytes:
    """The bytes of one mcap record (a `mcap.records` object) as the official writer lays it."""
    b = RecordBuilder()
    record.write(b)
    return b.end()


def _message_index_bytes(cid: int, ix: list) -> bytes:
    """One MessageIndex record (`mcap.records.MessageIndex`'s layout) from a flat
    [log_time, offset, log_time, offset, ...] list: one struct call."""
    n = len(ix)
    return struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 6 + 8 * n, cid, 8 * n, *ix)


class ChunkWriter:
    """An MCAP writer of our own with the official `mcap.writer.Writer`'s methods and output.

    Records are `mcap.records` objects written with their own `write` except the per-message
    ones: `add_message` appends one tuple to the chunk in progress (`pending`) and adds its
    record size to `size` (the chunk closes past `chunk_size`, as the official one does); when
    the chunk closes, one loop builds each Message record (one struct.pack of its fixed fields +
    the data) and each channel's MessageIndex entries (a flat list, one struct call per
    channel), one bytes join, one compression; the Statistics are counted per chunk.
    The file is the official Writer's byte for byte (same record order, chunk boundaries, CRCs,
    indexes and summary) when `zstd_level` is 3, the level `zstandard.compress` uses
    (tests/runlog/test_log_fast.py holds it to that); other levels change only the compressed bytes.
    Chunked, zstd, every index, statistics, summary offsets, CRCs as the official defaults."""

    def __init__(self, stream, chunk_size: int = CHUNK_SIZE, zstd_level: int = 3):
        self._stream = stream
        self.chunk_size = int(chunk_size)
        self._zstd = zstandard.ZstdCompressor(level=zstd_level)
        self._schemas: list = []
        self._channels: list = []
        self._attachment_indexes: list = []
        self._metadata_indexes: list = []
        self._chunk_indexes: list = []
        self._counts: dict[int, int] = {}       # channel -> messages (first-message order)
        self._n_messages = 0
        self._t_start = 0
        self._t_end = 0
        self._n_chunks = 0
        self._reset_chunk()

    def _reset_chunk(self) -> None:
        self.pending: list = []   # the chunk in progress: (cid, seq, log, publish, data) / (rec,)
        self.size = 0             # its uncompressed bytes so far

    # -- the official Writer's public methods

    def start(self, profile: str = "", library: str = "") -> None:
        self._stream.write(MCAP0_MAGIC + _record_bytes(Header(profile, library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        s = Schema(id=sid, data=data, encoding=encoding, name=name)
        self._schemas.append(s)
        self._in_chunk(_record_bytes(s))
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        cid = len(self._channels) + 1
        c = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                    metadata=dict(metadata or {}))
        self._channels.append(c)
        self._in_chunk(_record_bytes(c))
        return cid

    def _in_chunk(self, rec: bytes) -> None:
        self.pending.append((rec,))
        self.size += len(rec)
        if self.size > self.chunk_size:
            self._finish_chunk()

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """Hot path: one tuple appended; the record bytes and the index are built when the
        chunk closes (`LogWriter` inlines these lines; keep them the same)."""
        self.pending.append((channel_id, sequence, log_time, publish_time, data))
        self.size += MESSAGE_OVERHEAD + len(data)
        if self.size > self.chunk_size:
            self._finish_chunk()

    def check_size(self) -> None:
        """Close the chunk when it is over the chunk size (after an inlined add_message)."""
        if self.size > self.chunk_size:
            self._finish_chunk()

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str,
                       data: bytes) -> None:
        offset = self._stream.tell()
        rec = _record_bytes(Attachment(create_time=create_time, log_time=log_time, name=name,
                                       media_type=media_type, data=data))
        self._stream.write(rec)
        self._attachment_indexes.append(AttachmentIndex(
            offset=offset, length=len(rec), create_time=create_time, log_time=log_time,
            data_size=len(data), name=name, media_type=media_type))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._stream.tell()
        rec = _record_bytes(Metadata(name=name, metadata=data))
        self._stream.write(rec)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))

    def flush(self) -> None:
        """Close the chunk in progress (none when it has no message) and flush the stream."""
        self._finish_chunk()
        self._stream.flush()

    def _finish_chunk(self) -> None:
        pending = self.pending
        if not any(len(it) != 1 for it in pending):
            return                          # no message: the records wait for the next chunk
        parts: list = []
        ixs: dict[int, list] = {}
        off = 0
        n_msgs = 0
        for it in pending:
            if len(it) == 1:
                rec = it[0]
                parts.append(rec)
                off += len(rec)
                continue
            cid, seq, lt, pt, body = it
            n = len(body)
            parts.append(_MSG_HEAD(5, _MSG_FIXED + n, cid, seq, lt, pt))
            parts.append(body)
            ix = ixs.get(cid)
            if ix is None:
                ix = ixs[cid] = []
            ix.append(lt)
            ix.append(off)
            off += MESSAGE_OVERHEAD + n
            n_msgs += 1
        data = b"".join(parts)
        t0 = min(min(ix[0::2]) for ix in ixs.values())
        t1 = max(max(ix[0::2]) for ix in ixs.values())
        if self._n_messages == 0:
            self._t_start, self._t_end = t0, t1
        else:
            self._t_start = min(self._t_start, t0)
            self._t_end = max(self._t_end, t1)
        counts = self._counts
        for cid, ix in ixs.items():
            counts[cid] = counts.get(cid, 0) + len(ix) // 2
        self._n_messages += n_msgs
        self._n_chunks += 1
        packed = self._zstd.compress(data)
        chunk = _record_bytes(Chunk(compression="zstd", data=packed, message_start_time=t0,
                                    message_end_time=t1, uncompressed_crc=zlib.crc32(data),
                                    uncompressed_size=len(data)))
        stream = self._stream
        start = stream.tell()
        stream.write(chunk)
        index_start = start + len(chunk)
        offsets, pos, recs = {}, index_start, []
        for cid, ix in ixs.items():
            rec = _message_index_bytes(cid, ix)
            offsets[cid] = pos
            pos += len(rec)
            recs.append(rec)
        stream.write(b"".join(recs))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t0, message_end_time=t1, chunk_start_offset=start,
            chunk_length=len(chunk), message_index_offsets=offsets,
            message_index_length=pos - index_start, compression="zstd",
            compressed_size=len(packed), uncompressed_size=len(data)))
        self._reset_chunk()

    def finish(self) -> None:
        """The data end, the summary (schemas, channels, statistics, chunk / attachment /
        metadata indexes, summary offsets) and the footer. Does not close the stream."""
        self._finish_chunk()
        stream = self._stream
        stream.write(_record_bytes(DataEnd(0)))
        summary_start = stream.tell()
        groups = [
            (Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels),
            (Opcode.STATISTICS, [Statistics(
                attachment_count=len(self._attachment_indexes),
                channel_count=len(self._channels), channel_message_counts=self._counts,
                chunk_count=self._n_chunks, message_count=self._n_messages,
                metadata_count=len(self._metadata_indexes), message_start_time=self._t_start,
                message_end_time=self._t_end, schema_count=len(self._schemas))]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
            (Opcode.METADATA_INDEX, self._metadata_indexes),
        ]
        out, pos = [], summary_start
        offsets = []
        for opcode, recs in groups:
            blob = b"".join(_record_bytes(r) for r in recs)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=pos,
                                         group_length=len(blob)))
            out.append(blob)
            pos += len(blob)
        offset_start = pos
        out.extend(_record_bytes(o) for o in offsets)
        summary = b"".join(out)
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4,
                                     summary_start if summary else 0, offset_start), crc)
        footer = Footer(summary_start=summary_start if summary else 0,
                        summary_offset_start=offset_start, summary_crc=crc)
        stream.write(summary + _record_bytes(footer) + MCAP0_MAGIC)


class RawWriter:
    """The official mcap Writer (chunked, zstd) plus schema/channel de-duplication and log-time
    flushing: the layer LogWriter and merge/repair (runlog.reader) share."""

    def __init__(self, path: str | os.PathLike, *, flush_interval_ns: int, profile: str = "",
                 library: str | None = None, file=None, official: bool = False,
                 zstd_level: int | None = None):
        """`official`: write through mcap's own `Writer` (the reference; zstd level 3) instead
        of `ChunkWriter`; `zstd_level`: ChunkWriter's level (default ZSTD_LEVEL)."""
        self.file = file if file is not None else open_log_file(path)
        if official:
            self.w = Writer(self.file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        else:
            self.w = ChunkWriter(self.file, CHUNK_SIZE,
                                 ZSTD_LEVEL if zstd_level is None else zstd_level)
        self.w.start(profile=profile, library=library or _library())
        self.schemas: dict[tuple[str, str, bytes], int] = {}
        self.channels: dict[tuple, int] = {}
        self.interval = int(flush_interval_ns)
        self.next_flush = 0
        self.closed = False

    def schema(self, name: str, encoding: str, data: bytes) -> int:
        key = (name, encoding, bytes(data))
        sid = self.schemas.get(key)
        if sid is None:
            sid = self.schemas[key] = self.w.register_schema(name, encoding, bytes(data))
        return sid

    def channel(self, topic: str, schema_id: int, encoding: str = MESSAGE_ENCODING,
                metadata: dict[str, str] | None = None) -> int:
        md = dict(metadata or {})
        key = (topic, schema_id, encoding, tuple(sorted(md.items())))
        cid = self.channels.get(key)
        if cid is None:
            cid = self.channels[key] = self.w.register_channel(topic, encoding, schema_id, md)
        return cid

    def message(self, cid: int, log_time: int, data: bytes, publish_time: int,
                sequence: int = 0) -> None:
        self.w.add_message(cid, log_time, data, publish_time, sequence)
        if log_time >= self.next_flush:
            self.flush(log_time)

    def flush(self, log_time: int) -> None:
        """Close the chunk in progress and hand everything to the OS; next one by log time."""
        self.w.flush()
        self.next_flush = log_time + self.interval

    def attachment(self, name: str, data: bytes, media_type: str | None = None,
                   log_time: int = 0, create_time: int = 0) -> None:
        self.w.add_attachment(create_time=create_time, log_time=log_time, name=name,
                              media_type=media_type or _media_type(name), data=bytes(data))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self.w.add_metadata(name, dict(data))

    def finish(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.w.finish()
        finally:
            self.file.close()

    def abandon(self) -> None:
        """Close the file without the summary (the caller deletes it)."""
        self.closed = True
        self.file.close()


def _closed(*_a, **_k):
    raise RuntimeError("the log writer is closed")


class LogWriter:
    """One process's MCAP log. Use as a context manager or call close().

    `record(topic, t_ns, message)` / `record_json(topic, t_ns, data)` / `event(...)`: log time =
    publish time = t_ns (simulated ns); a channel (schema of runlog.schemas, or `register`) is
    created on a topic's first use. Nothing depends on the wall clock: the same records give the
    same bytes. `metadata`: {record name: {key: value}} or a flat dict (the record `run`);
    `attachments`: name -> bytes or str."""

    def __init__(self, path: str | os.PathLike, *, metadata: dict | None = None,
                 attachments: dict[str, bytes | str] | None = None,
                 flush_interval_ns: int = 1_000_000_000, source: str = "", fast: bool = True,
                 file=None, zstd_level: int | None = None):
        """`source` names the process (e.g. "plant"); it goes in the `file` field of /events.
        `fast`: True (default) writes with `ChunkWriter`, False with mcap's official `Writer`
        (the reference: same records, zstd level 3). `zstd_level`: ChunkWriter's chunk
        compression level (default ZSTD_LEVEL; 3 gives the official Writer's bytes).
        `file`: an open binary file to write instead of `path`."""
        self.path = str(path)
        self.source = source
        self._raw = RawWriter(path, flush_interval_ns=flush_interval_ns, file=file,
                              official=not fast, zstd_level=zstd_level)
        for name, data in (attachments or {}).items():
            self._raw.attachment(name, data.encode() if isinstance(data, str) else data)
        for name, rec in _metadata_records(metadata):
            self._raw.metadata(name, rec)
        self._raw.w.flush()  # header, attachments and metadata reach the OS at once
        self._chan: dict[str, int] = {}
        self._custom: dict[str, tuple[str, dict]] = {}
        self._add = self._raw.w.add_message
        self._cw = self._raw.w if fast else None    # ChunkWriter: add_message inlined below
        self.messages = 0

    # -- channels

    def register(self, topic: str, title: str, schema: dict) -> None:
        """Give `topic` a schema of your own (call before its first record)."""
        if topic in self._chan:
            raise ValueError(f"topic {topic} already has a channel")
        schema = dict(schema)
        schema.setdefault("title", title)
        self._custom[topic] = (title, schema)

    def _new_channel(self, topic: str) -> int:
        title, schema = self._custom.get(topic) or schema_for_topic(topic)
        sid = self._raw.schema(title, SCHEMA_ENCODING, orjson.dumps(schema))
        cid = self._chan[topic] = self._raw.channel(topic, sid)
        return cid

    # -- messages (hot path: keep it short)

    def record(self, topic: str, t_ns: int, message: dict) -> None:
        """Log one message on `topic` at log time = publish time = t_ns (int ns)."""
        self.record_json(topic, t_ns, orjson.dumps(message, default=_default, option=_OPTS))

    def record_json(self, topic: str, t_ns: int, data: bytes) -> None:
        """`record` of a message already encoded with `encode` (JSON bytes): a message logged
        on several topics or by several links is encoded once (docs/PERFORMANCE.md rule 5).
        With ChunkWriter its add_message is inlined (one tuple appended: one Python frame per
        message in the per-step path)."""
        cid = self._chan.get(topic)
        if cid is None:
            cid = self._new_channel(topic)
        t_ns = int(t_ns)
        cw = self._cw
        if cw is not None:
            cw.pending.append((cid, 0, t_ns, t_ns, data))
            cw.size += MESSAGE_OVERHEAD + len(data)
            if cw.size > cw.chunk_size:
                cw.check_size()
        else:
            self._add(cid, t_ns, data, t_ns)
        self.messages += 1
        raw = self._raw
        if t_ns >= raw.next_flush:
            raw.flush(t_ns)

    def event(self, t_ns: int, level: str | int, name: str, text: str) -> None:
        """A foxglove.Log on /events. level: debug | info | warning | error | fatal (or 0-5);
        name: the event kind (mode, arming, contact, failsafe, outcome, ...); text: what."""
        self.record("/events", int(t_ns), event_message(t_ns, level, name, text, self.source))

    def flush(self) -> None:
        """Write the chunk in progress now (the writer also does this by log time)."""
        if not self._raw.closed:
            self._raw.w.flush()

    def close(self) -> None:
        """Finish the file (summary, footer). Idempotent."""
        if self._raw.closed:
            return
        self._add = _closed
        self._cw = None
        self._raw.finish()

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
