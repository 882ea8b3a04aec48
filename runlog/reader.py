"""Reading the run log (docs/LOG.md): `read_log` / `LogReader`, and `merge` / `repair`, which copy
logs through the writer's `RawWriter`.

The reader scans the file's records itself (no summary needed), so a file cut short (killed
writer, truncated or damaged bytes) reads up to its last complete chunk with `.truncated` and
`.problem` set; a missing or non-MCAP file raises `LogError` (one line). Merge orders the parts'
messages by log time and derives /tf and /scene from /truth (runlog.scene.SceneDeriver).
"""

from __future__ import annotations

import heapq
import io
import os
import struct
import zlib
from pathlib import Path
from typing import Any, Iterable, Iterator, NamedTuple

import orjson
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema

from .scene import SceneDeriver
from .schemas import schema_for_topic
from .writer import SCHEMA_ENCODING, LogError, RawWriter, encode

__all__ = ["LogReader", "LogMessage", "read_log", "merge", "repair", "MAGIC"]

MAGIC = b"\x89MCAP0\r\n"


class LogMessage(NamedTuple):
    topic: str
    t_ns: int
    message: Any    # the decoded JSON (dict); raw bytes for a channel that is not JSON
    schema: str     # schema name, e.g. aerotool.Truth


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


def _chunk_records(chunk: Chunk) -> list:
    """The Schema / Channel / Message records of a chunk, its CRC checked (ValueError)."""
    data = _decompress(chunk)
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError(f"crc validation failed in Chunk, expected: {chunk.uncompressed_crc}, "
                         f"calculated: {zlib.crc32(data)}")
    out: list = []
    pos, n = 0, len(data)
    while pos < n:
        op, length = _REC_HEAD.unpack_from(data, pos)
        body = data[pos + 9:pos + 9 + length]
        if op == Opcode.MESSAGE:
            out.append(_parse(Message, body, length))
        elif op == Opcode.CHANNEL:
            out.append(_parse(Channel, body))
        elif op == Opcode.SCHEMA:
            out.append(_parse(Schema, body))
        pos += 9 + length
    return out


def _opname(op: int) -> str:
    try:
        return Opcode(op).name.lower()
    except ValueError:
        return f"opcode 0x{op:02x}"


class LogReader:
    """An MCAP log opened for reading. Iterating yields `LogMessage(topic, t_ns, message,
    schema)` in file order (a writer's records are in its time order; a merged file is in log-time
    order). `.truncated` / `.problem` (where and why it ends early) are known once the file is
    opened and final after iteration, since a damaged chunk is only found when decompressed."""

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
                        records = _chunk_records(chunk)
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


def _mission_of(readers) -> tuple[Any, str]:
    for _name, r in readers:
        text = r.attachments.get("mission.toml")
        if text is None:
            continue
        try:
            from aerotool.mission.model import parse_mission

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
    w = RawWriter(tmp, flush_interval_ns=flush_interval_ns, profile=first.profile)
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
                deriver = SceneDeriver(mission)
                derived = "/tf and /scene derived from /truth at merge"
        dchan: dict[str, int] = {}

        def derived_channel(topic: str) -> int:
            cid = dchan.get(topic)
            if cid is None:
                title, schema = schema_for_topic(topic)
                sid = w.schema(title, SCHEMA_ENCODING, orjson.dumps(schema))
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
            w.abandon()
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
    /truth and the mission.toml attachment (runlog.scene): /tf world -> base_link at 50 Hz,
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
