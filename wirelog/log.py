"""The run log: MCAP writer, reader, merge and repair (LOG.md).

Writing (both processes): `LogWriter(path, metadata=..., attachments=...)`, then
`record(topic, t_ns, message)` and `event(t_ns, level, name, text)`, then `close()`.
- Profile "", every channel `message_encoding` "json" with a `jsonschema` schema
  (wirelog.schemas: /truth, /offboard/status, /events, /tf, /scene, /mavlink/{in,out}/<NAME>).
  A channel is created on the first use of its topic.
- Messages are encoded once with orjson (non-finite floats -> null, as LOG.md requires; bytes ->
  list of ints; tuples -> arrays) and handed to the official `mcap` writer; `record_json` takes
  bytes already encoded with `encode` (a message logged by two links is encoded once). The
  per-message path appends the message record to the official writer's own chunk builder and
  statistics (`_fast_adder`, about 4x cheaper than `Writer.add_message`; the same bytes, held by
  tests/test_log_fast.py; `fast=False` uses add_message), and chunks are compressed with zstd
  level 1 (`_zstd_level_1`: ~30 % less CPU than level 3 here, files no bigger).
- log_time = publish_time = t_ns (simulated ns since plant boot). Nothing in the file depends on
  the wall clock (attachments/metadata carry create/log time 0), so the same records give the
  same bytes.
- Chunked, zstd; the chunk in progress is closed and written to the OS at least every
  `flush_interval_ns` of log time (and at the first record), so a writer killed with SIGKILL
  loses at most about that much, and the file stays readable up to the last chunk.
- `metadata`: `{"run": {"mission": ..., "seed": ..., ...}}` (record name -> key/values), or a flat
  dict which becomes the record `run`; values that are not strings are written as JSON text.
  `run_metadata(...)` builds the `run` record. `attachments`: name -> bytes or str (the mission's
  exact TOML goes in as `mission.toml`).
Not thread-safe: one writer per process, used from one thread.

Reading: `read_log(path, topics=None)` returns a `LogReader`: iterate it for
`LogMessage(topic, t_ns, message, schema)` in file order (a writer's records are in its time
order; a merged file is in log-time order). It reads a file cut short (killed writer, truncated or
damaged bytes) up to the last complete chunk: `.truncated` is then True and `.problem` says where
and why (known after the file is opened, final after iteration, since a damaged chunk is only
found when it is decompressed). A missing or non-MCAP file raises `LogError` (one line).

`merge(parts, out)`: the per-process parts of one run into one file, messages ordered by log_time
(ties: the order of `parts`, then each part's file order), channels unified by topic (and
schema), attachments and metadata kept (identical duplicates once), plus a metadata record
`merge` that says which parts were cut short. Unless a part already has them, merge also derives
Foxglove's 3D topics from /truth and the mission (/tf 50 Hz, /scene 1 Hz, see wirelog.scene), so
the processes need not log them in their hot path. `repair(path, out)`: a clean copy of a file
cut short, with a metadata record `repair`.
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import subprocess
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

import orjson
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk
from mcap.writer import CompressionType, Writer
from mcap.writer import __version__ as _MCAP_VERSION

from .schemas import LOG_LEVELS, schema_for_topic

__all__ = [
    "LogWriter", "LogReader", "LogMessage", "LogError", "read_log", "merge", "repair",
    "run_metadata", "git_commit", "aerotool_version", "encode", "open_log_file", "event_message",
]

MAGIC = b"\x89MCAP0\r\n"
_SCHEMA_ENCODING = "jsonschema"
_MESSAGE_ENCODING = "json"
_CHUNK_SIZE = 1 << 20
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
    """The `run` metadata record of LOG.md: mission name, seed, mode (lockstep | realtime),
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
    return f"aerotool {aerotool_version()}; mcap-python {_MCAP_VERSION}"


# ---------------------------------------------------------------------------------------------
# writing


class _RawWriter:
    """The official mcap Writer plus schema/channel de-duplication and log-time flushing."""

    def __init__(self, path: str | os.PathLike, *, flush_interval_ns: int, profile: str = "",
                 library: str | None = None, file=None):
        if file is not None:
            self.file = file
        else:
            self.file = open_log_file(path)
        self.w = Writer(self.file, chunk_size=_CHUNK_SIZE, compression=CompressionType.ZSTD)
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

    def channel(self, topic: str, schema_id: int, encoding: str = _MESSAGE_ENCODING,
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


def _closed(*_a, **_k):
    raise RuntimeError("the log writer is closed")


def _zstd_level_1() -> None:
    """mcap's Writer compresses every chunk with `zstandard.compress` (level 3); level 1 costs
    about 30 % less CPU on our JSON chunks (1.6 vs 2.3 ms per second of flight) and gives even
    smaller files. mcap.writer looks the module up at each chunk, so it gets a stand-in whose
    `compress` is a level-1 compressor (process-wide; wirelog.log is aerotool's only MCAP writer).
    Any zstd reader decompresses the result."""
    try:
        import mcap.writer as mw
        import zstandard
    except ImportError:  # pragma: no cover
        return
    if getattr(mw, "zstandard", None) is not zstandard:
        return

    class _Zstd:
        compress = staticmethod(zstandard.ZstdCompressor(level=1).compress)

    mw.zstandard = _Zstd


_zstd_level_1()

_MSG_REC = struct.Struct("<BQHIQQ")   # opcode, record length, channel, sequence, log, publish
_INDEX_HEAD = struct.Struct("<BQHI")  # opcode, record length, channel, records length
_FAST_INDEX = None


def _fast_index_class():
    """mcap's MessageIndex whose `write` packs all entries at once (the official one makes two
    struct calls and stream writes per message; same bytes)."""
    global _FAST_INDEX
    if _FAST_INDEX is None:
        from mcap.records import MessageIndex

        class _MessageIndex(MessageIndex):
            def write(self, stream) -> None:
                recs = self.records
                n = len(recs)
                flat = [v for pair in recs for v in pair]
                stream.write(_INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + 16 * n, self.channel_id,
                                              16 * n))
                stream.write(struct.pack(f"<{2 * n}Q", *flat))

        _FAST_INDEX = _MessageIndex
    return _FAST_INDEX


def _fast_adder(w: Writer):
    """`add(channel_id, t_ns, data)`: the same bytes and summary as
    `w.add_message(channel_id, t_ns, data, t_ns, 0)` of the official mcap Writer (chunked), in
    about a quarter of its time (its per-message record objects and stream writes are the
    logging hot path, PERFORMANCE.md rule 5). It works on the Writer's own chunk builder and
    statistics, so chunking, indexes and the summary stay the library's; None when those
    internals are not the expected ones (another mcap version): the caller then uses add_message.
    tests/test_log.py holds the two byte for byte."""
    try:
        stats = w._Writer__statistics
        cb = w._Writer__chunk_builder
        rb = cb.record_writer
        maybe_finalize = w._Writer__maybe_finalize_chunk
        chunk_size = w._Writer__chunk_size
        counts = stats.channel_message_counts
        indices = cb.message_indices
        for obj, names in ((stats, ("message_count", "message_start_time", "message_end_time")),
                           (cb, ("num_messages", "message_start_time", "message_end_time"))):
            for n in names:
                if not isinstance(getattr(obj, n), int):
                    return None
        rb._buffer.tell()
        MessageIndex = _fast_index_class()
    except (AttributeError, TypeError, ImportError):
        return None
    pack = _MSG_REC.pack

    def add(cid: int, t: int, data: bytes) -> None:
        if stats.message_count == 0:
            stats.message_start_time = t
        elif t < stats.message_start_time:
            stats.message_start_time = t
        if t > stats.message_end_time:
            stats.message_end_time = t
        counts[cid] += 1
        stats.message_count += 1
        if cb.num_messages == 0:
            cb.message_start_time = t
        elif t < cb.message_start_time:
            cb.message_start_time = t
        if t > cb.message_end_time:
            cb.message_end_time = t
        buf = rb._buffer
        off = buf.tell()
        mi = indices.get(cid)
        if mi is None:
            mi = indices[cid] = MessageIndex(channel_id=cid, records=[])
        mi.records.append((t, off))
        cb.num_messages += 1
        buf.write(pack(5, 22 + len(data), cid, 0, t, t))
        buf.write(data)
        if buf.tell() > chunk_size:
            maybe_finalize()

    return add


class LogWriter:
    """One process's MCAP log (see the module doc). Use as a context manager or call close()."""

    def __init__(self, path: str | os.PathLike, *, metadata: dict | None = None,
                 attachments: dict[str, bytes | str] | None = None,
                 flush_interval_ns: int = 1_000_000_000, source: str = "", fast: bool = True,
                 file=None):
        """`source` names the process (e.g. "plant"); it goes in the `file` field of /events.
        `fast` False: every message through the official `Writer.add_message` (same bytes).
        `file`: an open binary file to write instead of opening `path`."""
        self.path = str(path)
        self.source = source
        self._raw = _RawWriter(path, flush_interval_ns=flush_interval_ns, file=file)
        for name, data in (attachments or {}).items():
            self._raw.attachment(name, data.encode() if isinstance(data, str) else data)
        for name, rec in _metadata_records(metadata):
            self._raw.metadata(name, rec)
        self._raw.w.flush()  # header, attachments and metadata reach the OS at once
        self._chan: dict[str, int] = {}
        self._custom: dict[str, tuple[str, dict]] = {}
        w = self._raw.w
        add = _fast_adder(w) if fast else None
        if add is None:
            official = w.add_message

            def add(cid: int, t: int, data: bytes) -> None:
                official(cid, t, data, t)
        self._add = add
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
        sid = self._raw.schema(title, _SCHEMA_ENCODING, orjson.dumps(schema))
        cid = self._chan[topic] = self._raw.channel(topic, sid)
        return cid

    # -- messages (hot path: keep it short)

    def record(self, topic: str, t_ns: int, message: dict) -> None:
        """Log one message on `topic` at log time = publish time = t_ns (int ns)."""
        cid = self._chan.get(topic)
        if cid is None:
            cid = self._new_channel(topic)
        t_ns = int(t_ns)
        self._add(cid, t_ns, orjson.dumps(message, default=_default, option=_OPTS))
        self.messages += 1
        raw = self._raw
        if t_ns >= raw.next_flush:
            raw.flush(t_ns)

    def record_json(self, topic: str, t_ns: int, data: bytes) -> None:
        """`record` of a message already encoded with `encode` (JSON bytes): a message logged
        on several topics or by several links is encoded once (PERFORMANCE.md rule 5)."""
        cid = self._chan.get(topic)
        if cid is None:
            cid = self._new_channel(topic)
        t_ns = int(t_ns)
        self._add(cid, t_ns, data)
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
        self._raw.finish()

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------
# reading


class LogMessage(NamedTuple):
    topic: str
    t_ns: int
    message: Any    # the decoded JSON (dict); raw bytes for a channel that is not JSON
    schema: str     # schema name, e.g. aerotool.Truth


_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, crc
_REC_HEAD = struct.Struct("<BQ")
_MSG_HEAD = struct.Struct("<HIQQ")    # channel, sequence, log_time, publish_time


def _parse(cls, data: bytes, *args):
    return cls.read(ReadDataStream(io.BytesIO(data)), *args)


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == "":
        return chunk.data
    raise LogError(f"unsupported chunk compression {chunk.compression!r}")


def _opname(op: int) -> str:
    try:
        return Opcode(op).name.lower()
    except ValueError:
        return f"opcode 0x{op:02x}"


class LogReader:
    """An MCAP log opened for reading (see the module doc). Iterating yields `LogMessage`s."""

    def __init__(self, path: str | os.PathLike, topics: Iterable[str] | None = None):
        self.path = str(path)
        self._topics = None if topics is None else set(topics)
        self.truncated = False
        self.problem: str | None = None
        self.profile = ""
        self.library = ""
        self.metadata_records: list[tuple[str, dict[str, str]]] = []
        self.attachment_records: list[Attachment] = []
        self.complete_footer = False
        self._items: list[tuple] = []  # ("chunk", offset, length, start, end) | ("rec", ...)
        self.size = 0
        self._scan()

    # -- public views

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        """name -> key/values (records with the same name merged; the first value wins)."""
        out: dict[str, dict[str, str]] = {}
        for name, rec in self.metadata_records:
            d = out.setdefault(name, {})
            for k, v in rec.items():
                d.setdefault(k, v)
        return out

    @property
    def attachments(self) -> dict[str, bytes]:
        """name -> data (the first attachment of a name)."""
        out: dict[str, bytes] = {}
        for a in self.attachment_records:
            out.setdefault(a.name, a.data)
        return out

    @property
    def parts_cut_short(self) -> list[str]:
        """For a merged file: the parts that were cut short (from the `merge` record)."""
        rec = self.metadata.get("merge", {})
        try:
            return list(orjson.loads(rec.get("cut_short", "[]")))
        except orjson.JSONDecodeError:
            return []

    def _cut(self, why: str) -> None:
        if not self.truncated:
            self.truncated = True
            self.problem = why

    # -- structural scan (no decompression)

    def _scan(self) -> None:
        p = Path(self.path)
        if not p.exists():
            raise LogError(f"{self.path}: log file not found")
        if p.is_dir():
            raise LogError(f"{self.path}: expected an MCAP file, got a directory")
        try:
            f = open(p, "rb")  # noqa: SIM115
        except OSError as e:
            raise LogError(f"{self.path}: cannot read the log: {e.strerror or e}") from None
        with f:
            f.seek(0, os.SEEK_END)
            self.size = size = f.tell()
            f.seek(0)
            if f.read(8) != MAGIC:
                raise LogError(f"{self.path}: not an MCAP file" +
                               (" (empty)" if size == 0 else ""))
            pos, data_end = 8, False
            while True:
                head = f.read(9)
                if len(head) < 9:
                    if head:
                        self._cut(f"cut short inside a record header at byte {pos} of {size}")
                    else:
                        self._cut(f"ends at byte {size} without the MCAP footer (the writer was "
                                  f"killed or the file was cut short)")
                    break
                op, length = _REC_HEAD.unpack(head)
                body_at = pos + 9
                if body_at + length > size:
                    self._cut(f"cut short inside a {_opname(op)} record at byte {pos} of {size}")
                    break
                if op == Opcode.FOOTER:
                    f.seek(body_at + length)
                    if f.read(8) == MAGIC:
                        self.complete_footer = True
                    else:
                        self._cut("the MCAP footer is not followed by the closing magic")
                    break
                if op == Opcode.CHUNK and not data_end:
                    start, end = struct.unpack("<QQ", f.read(16)) if length >= 16 else (0, 0)
                    self._items.append(("chunk", body_at, length, start, end))
                elif op == Opcode.MESSAGE and not data_end and length >= 22:
                    ch, seq, lt, pt = _MSG_HEAD.unpack(f.read(22))
                    self._items.append(("rec", op, body_at, length, lt, lt))
                elif op in (Opcode.SCHEMA, Opcode.CHANNEL) and not data_end:
                    self._items.append(("rec", op, body_at, length, None, None))
                elif op in (Opcode.HEADER, Opcode.ATTACHMENT, Opcode.METADATA):
                    f.seek(body_at)
                    body = f.read(length)
                    try:
                        if op == Opcode.HEADER:
                            h = _parse(Header, body)
                            self.profile, self.library = h.profile, h.library
                        elif op == Opcode.ATTACHMENT:
                            self.attachment_records.append(_parse(Attachment, body))
                        else:
                            m = _parse(Metadata, body)
                            self.metadata_records.append((m.name, m.metadata))
                    except Exception as e:  # noqa: BLE001 - damaged bytes
                        self._cut(f"damaged {_opname(op)} record at byte {pos}: {e}")
                        break
                elif op == Opcode.DATA_END:
                    data_end = True
                pos = body_at + length
                f.seek(pos)

    # -- records in file order

    def _records_by_item(self) -> Iterator[tuple[int, list[tuple[str, Any]]]]:
        """(item index, [("schema", Schema) | ("channel", Channel) | ("message", Message)]) for
        each chunk / top-level record, in file order. Stops at a damaged chunk (marks the cut)."""
        with open(self.path, "rb") as f:
            for i, item in enumerate(self._items):
                if item[0] == "chunk":
                    _, at, length, _s, _e = item
                    f.seek(at)
                    try:
                        chunk = _parse(Chunk, f.read(length))
                        records = breakup_chunk(chunk, validate_crc=True)
                    except Exception as e:  # noqa: BLE001 - corrupt / cut chunk
                        self._cut(f"damaged chunk at byte {at - 9}: {e}")
                        return
                else:
                    _, op, at, length, _s, _e = item
                    f.seek(at)
                    body = f.read(length)
                    try:
                        if op == Opcode.MESSAGE:
                            records = [_parse(Message, body, length)]
                        elif op == Opcode.SCHEMA:
                            records = [_parse(Schema, body)]
                        else:
                            records = [_parse(Channel, body)]
                    except Exception as e:  # noqa: BLE001
                        self._cut(f"damaged {_opname(op)} record at byte {at - 9}: {e}")
                        return
                out = []
                for r in records:
                    if isinstance(r, Message):
                        out.append(("message", r))
                    elif isinstance(r, Channel):
                        out.append(("channel", r))
                    elif isinstance(r, Schema):
                        out.append(("schema", r))
                yield i, out

    def _records(self) -> Iterator[tuple[str, Any]]:
        """The records of every chunk / top-level record, in file order."""
        for _i, records in self._records_by_item():
            yield from records

    def __iter__(self) -> Iterator[LogMessage]:
        schemas: dict[int, Schema] = {}
        want: dict[int, tuple[str, str, bool] | None] = {}
        loads = orjson.loads
        topics = self._topics
        for kind, r in self._records():
            if kind == "message":
                w = want.get(r.channel_id)
                if w is None:
                    continue
                topic, sname, is_json = w
                if is_json:
                    try:
                        msg = loads(r.data)
                    except orjson.JSONDecodeError as e:
                        raise LogError(f"{self.path}: bad JSON on {topic} at log time "
                                       f"{r.log_time} ns: {e}") from None
                else:
                    msg = r.data
                yield LogMessage(topic, r.log_time, msg, sname)
            elif kind == "channel":
                if topics is not None and r.topic not in topics:
                    want[r.id] = None
                    continue
                s = schemas.get(r.schema_id)
                want[r.id] = (r.topic, s.name if s else "", r.message_encoding == "json")
            else:
                schemas[r.id] = r

    def topics(self) -> set[str]:
        """The topics of every channel in the file (decompresses chunks, decodes no message)."""
        out: set[str] = set()
        with open(self.path, "rb") as f:
            for item in self._items:
                if item[0] == "chunk":
                    _, at, length, _s, _e = item
                    f.seek(at)
                    try:
                        chunk = _parse(Chunk, f.read(length))
                        data = _decompress(chunk)
                    except Exception:  # noqa: BLE001 - damaged: the iteration reports it
                        break
                    pos, n = 0, len(data)
                    while pos + 9 <= n:
                        op, length2 = _REC_HEAD.unpack_from(data, pos)
                        if op == Opcode.CHANNEL:
                            out.add(_parse(Channel, data[pos + 9:pos + 9 + length2]).topic)
                        pos += 9 + length2
                elif item[1] == Opcode.CHANNEL:
                    f.seek(item[2])
                    out.add(_parse(Channel, f.read(item[3])).topic)
        return out

    def channels(self) -> dict[str, str]:
        """topic -> schema name, for every channel in the file (decompresses the chunks)."""
        schemas: dict[int, str] = {}
        out: dict[str, str] = {}
        for kind, r in self._records():
            if kind == "schema":
                schemas[r.id] = r.name
            elif kind == "channel":
                out.setdefault(r.topic, schemas.get(r.schema_id, ""))
        return out


def read_log(path: str | os.PathLike, topics: Iterable[str] | None = None) -> LogReader:
    """Open a log for reading; iterate the result for (topic, t_ns, message, schema).
    `topics` limits decoding to those topics. Raises `LogError` for a missing / non-MCAP file."""
    return LogReader(path, topics)


# ---------------------------------------------------------------------------------------------
# merge and repair


def _part_stream(reader: LogReader, part: int) -> Iterator[tuple]:
    """A part's messages in (log_time, file order), holding back what a later chunk could precede.

    Chunk time ranges come from the scan; messages of chunk i are released once every message
    still to come (chunks i+1...) starts no earlier than them."""
    items = reader._items
    n = len(items)
    inf = 1 << 64
    suffix = [inf] * (n + 1)
    for i in range(n - 1, -1, -1):
        st = items[i][-2]
        suffix[i] = min(inf if st is None else st, suffix[i + 1])
    heap: list[tuple] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    seq = 0
    for i, records in reader._records_by_item():
        for kind, r in records:
            if kind == "schema":
                schemas[r.id] = r
            elif kind == "channel":
                channels[r.id] = r
            else:
                ch = channels.get(r.channel_id)
                if ch is None:
                    continue
                heapq.heappush(heap, (r.log_time, part, seq, r, ch, schemas.get(ch.schema_id)))
                seq += 1
        bound = suffix[i + 1]
        while heap and heap[0][0] <= bound:
            yield heapq.heappop(heap)
    while heap:
        yield heapq.heappop(heap)


class _SceneDeriver:
    """Foxglove 3D topics derived from /truth at merge time (off the simulation's hot path):
    /tf world -> base_link every `tf_period_ns`, /scene (surface, ground, vehicle + tool) and the
    fixed /tf map -> world every `scene_period_ns`, and a contact-force arrow on /scene every
    `arrow_period_ns` while in contact (it expires after 1.5 periods)."""

    def __init__(self, mission, tf_period_ns: int = 20_000_000,
                 scene_period_ns: int = 1_000_000_000, arrow_period_ns: int = 100_000_000):
        self.mission = mission
        self.periods = (tf_period_ns, scene_period_ns, arrow_period_ns)
        self.next = [0, 0, 0]

    def after_truth(self, t_ns: int, data: bytes) -> list[tuple[str, dict]]:
        from . import scene

        tf_p, sc_p, ar_p = self.periods
        out: list[tuple[str, dict]] = []
        due = [t_ns >= n for n in self.next]
        if not any(due):
            return out
        try:
            m = orjson.loads(data)
            pos, quat = m["position_ned_m"], m["quaternion_wxyz"]
            if None in pos or None in quat:
                return out
        except (orjson.JSONDecodeError, KeyError, TypeError):
            return out
        if due[1]:
            out.append(("/tf", scene.view_frame_transform(t_ns)))
            out.append(("/scene", scene.scene_update(self.mission, t_ns)))
            self.next[1] = t_ns + sc_p
        if due[0]:
            out.append(("/tf", scene.frame_transform(t_ns, pos, quat)))
            self.next[0] = t_ns + tf_p
        if due[2]:
            tip, fe = m.get("tool_tip_ned_m"), m.get("contact_force_ned_n")
            if m.get("in_contact") and tip and fe and None not in tip and None not in fe:
                out.append(("/scene", {"deletions": [], "entities": [scene.force_arrow_entity(
                    t_ns, tip, fe, lifetime_ns=ar_p * 3 // 2)]}))
            self.next[2] = t_ns + ar_p
        return out


def _mission_of(readers) -> tuple[Any, str]:
    for _name, r in readers:
        text = r.attachments.get("mission.toml")
        if text is None:
            continue
        try:
            from mission.model import parse_mission

            return parse_mission(text.decode("utf-8"), "mission.toml"), ""
        except Exception as e:  # noqa: BLE001 - a bad attachment: no scene, still merge
            return None, f"mission.toml attachment unusable: {e}"
    return None, "no mission.toml attachment"


def _copy(readers: list[tuple[str, LogReader | None, str | None]], out: str | os.PathLike,
          kind: str, flush_interval_ns: int, derive_scene: bool = False) -> dict:
    out = Path(out)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    status: dict[str, str] = {}
    names = [name for name, _r, _e in readers]
    good = [(name, r) for name, r, _e in readers if r is not None]
    first = good[0][1]
    w = _RawWriter(tmp, flush_interval_ns=flush_interval_ns, profile=first.profile)
    ok = False
    try:
        seen_att: set = set()
        for _name, r in good:
            for a in r.attachment_records:
                key = (a.name, a.media_type, a.data)
                if key not in seen_att:
                    seen_att.add(key)
                    w.attachment(a.name, a.data, a.media_type, a.log_time, a.create_time)
        seen_md: list = []
        for _name, r in good:
            for mname, rec in r.metadata_records:
                key = (mname, tuple(rec.items()))
                if key not in seen_md:
                    seen_md.append(key)
                    w.metadata(mname, rec)
        deriver, derived = None, ""
        if derive_scene:
            present = set().union(*(r.topics() for _n, r in good)) & {"/tf", "/scene"}
            mission, why = _mission_of(good)
            if present:
                derived = f"not derived: the parts have {', '.join(sorted(present))}"
            elif mission is None:
                derived = f"not derived: {why}"
            else:
                deriver = _SceneDeriver(mission)
                derived = "/tf and /scene derived from /truth at merge"
        dchan: dict[str, int] = {}

        def derived_channel(topic: str) -> int:
            cid = dchan.get(topic)
            if cid is None:
                title, schema = schema_for_topic(topic)
                sid = w.schema(title, _SCHEMA_ENCODING, orjson.dumps(schema))
                cid = dchan[topic] = w.channel(topic, sid)
            return cid

        streams = [_part_stream(r, i) for i, (_name, r) in enumerate(good)]
        cmap: dict[tuple, int] = {}
        count = 0
        for log_time, _part, _seq, msg, ch, sch in heapq.merge(*streams):
            key = (ch.topic, ch.message_encoding, sch.name if sch else "",
                   sch.encoding if sch else "", sch.data if sch else b"",
                   tuple(sorted(ch.metadata.items())))
            cid = cmap.get(key)
            if cid is None:
                sid = w.schema(sch.name, sch.encoding, sch.data) if sch else 0
                cid = cmap[key] = w.channel(ch.topic, sid, ch.message_encoding, ch.metadata)
            w.message(cid, log_time, msg.data, msg.publish_time, msg.sequence)
            count += 1
            if deriver is not None and ch.topic == "/truth":
                for topic, dmsg in deriver.after_truth(log_time, msg.data):
                    w.message(derived_channel(topic), log_time, encode(dmsg), log_time)
                    count += 1
        cut = []
        for name, r, err in readers:
            if r is None:
                status[name] = f"unreadable: {err}"
                cut.append(name)
            elif r.truncated:
                status[name] = f"cut short: {r.problem}"
                cut.append(name)
            else:
                status[name] = "complete"
        if kind == "merge":
            rec = {"parts": orjson.dumps(names).decode(), "cut_short": orjson.dumps(cut).decode()}
            rec.update({f"part:{n}": s for n, s in status.items()})
            if derive_scene:
                rec["scene"] = derived
        else:
            rec = {"source": names[0], "status": status[names[0]]}
        w.metadata(kind, rec)
        w.finish()
        os.replace(tmp, out)
        ok = True
    finally:
        if not ok:
            w.closed = True
            w.file.close()
            tmp.unlink(missing_ok=True)
    return {"out": str(out), "messages": count, "cut_short": cut, "status": status}


def merge(parts: list[str | os.PathLike], out: str | os.PathLike, *,
          flush_interval_ns: int = 1_000_000_000, derive_scene: bool = True) -> dict:
    """Merge the per-process parts of a run into one MCAP ordered by log_time.

    Ties are broken by the order of `parts`, then by each part's file order. A part that is cut
    short contributes what it holds; a part that is missing or not MCAP is skipped. Both are named
    in the metadata record `merge` (keys: parts, cut_short = JSON lists of part file names, the
    latter holding the parts cut short or unreadable, and
    `part:<name>` = complete | cut short: why | unreadable: why).

    With `derive_scene` (default) and when no part has /tf or /scene, the 3D view is derived from
    /truth and the mission.toml attachment (wirelog.scene): /tf world -> base_link at 50 Hz,
    /scene + /tf map -> world at 1 Hz, a contact-force arrow at 10 Hz; the `merge` record's key
    `scene` says what was done. Returns {"out", "messages", "cut_short", "status"} (messages
    counts the derived ones too). Raises LogError if no part is readable."""
    readers = []
    for p in parts:
        name = Path(p).name
        try:
            readers.append((name, LogReader(p), None))
        except LogError as e:
            readers.append((name, None, str(e)))
    if not any(r is not None for _n, r, _e in readers):
        raise LogError("; ".join(e for _n, _r, e in readers if e) or "merge: no parts given")
    return _copy(readers, out, "merge", flush_interval_ns, derive_scene)


def repair(path: str | os.PathLike, out: str | os.PathLike, *,
           flush_interval_ns: int = 1_000_000_000) -> dict:
    """Write a clean, complete copy of a log (e.g. one whose writer was killed): everything that
    can be read, in log-time order, with a metadata record `repair` (source, status). `out` may be
    `path` itself (the copy replaces it atomically). Returns {"out", "messages", "cut_short",
    "status"}."""
    r = LogReader(path)
    return _copy([(Path(path).name, r, None)], out, "repair", flush_interval_ns)
