"""Writing the run log (LOG.md): `LogWriter`, one process's MCAP file, and the helpers around it.

Every record goes through the official `mcap.writer.Writer`'s public API (register_schema /
register_channel / add_message / add_attachment / add_metadata / flush / finish); nothing in the
library is patched or reached into. Messages are JSON encoded once with orjson (`encode`); the
chunk in progress is flushed at least every `flush_interval_ns` of log time. Not thread-safe.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from typing import Any

import mcap
import orjson
from mcap.writer import CompressionType, Writer

from .schemas import LOG_LEVELS, schema_for_topic

__all__ = [
    "LogWriter", "LogError", "run_metadata", "git_commit", "aerotool_version", "encode",
    "open_log_file", "event_message",
]

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
CHUNK_SIZE = 1 << 20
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


class RawWriter:
    """The official mcap Writer (chunked, zstd) plus schema/channel de-duplication and log-time
    flushing: the layer LogWriter and merge/repair (wirelog.reader) share."""

    def __init__(self, path: str | os.PathLike, *, flush_interval_ns: int, profile: str = "",
                 library: str | None = None, file=None):
        self.file = file if file is not None else open_log_file(path)
        self.w = Writer(self.file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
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
    publish time = t_ns (simulated ns); a channel (schema of wirelog.schemas, or `register`) is
    created on a topic's first use. Nothing depends on the wall clock: the same records give the
    same bytes. `metadata`: {record name: {key: value}} or a flat dict (the record `run`);
    `attachments`: name -> bytes or str."""

    def __init__(self, path: str | os.PathLike, *, metadata: dict | None = None,
                 attachments: dict[str, bytes | str] | None = None,
                 flush_interval_ns: int = 1_000_000_000, source: str = "", fast: bool = True,
                 file=None):
        """`source` names the process (e.g. "plant"); it goes in the `file` field of /events.
        `fast`: ignored (there is one path, the official Writer.add_message; kept so that
        callers need not change). `file`: an open binary file to write instead of `path`."""
        del fast
        self.path = str(path)
        self.source = source
        self._raw = RawWriter(path, flush_interval_ns=flush_interval_ns, file=file)
        for name, data in (attachments or {}).items():
            self._raw.attachment(name, data.encode() if isinstance(data, str) else data)
        for name, rec in _metadata_records(metadata):
            self._raw.metadata(name, rec)
        self._raw.w.flush()  # header, attachments and metadata reach the OS at once
        self._chan: dict[str, int] = {}
        self._custom: dict[str, tuple[str, dict]] = {}
        self._add = self._raw.w.add_message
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
        cid = self._chan.get(topic)
        if cid is None:
            cid = self._new_channel(topic)
        t_ns = int(t_ns)
        self._add(cid, t_ns, orjson.dumps(message, default=_default, option=_OPTS), t_ns)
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
        self._raw.finish()

    def __enter__(self) -> "LogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
