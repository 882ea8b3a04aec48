"""Fast MAVLink 2 encode/decode of the hot messages, generated from the dialect's own metadata.

Pymavlink's exact bytes and `to_dict()` dictionaries, without its per-packet objects
(docs/PERFORMANCE.md); `Codec` (encode, frame, decode) and `split` (a datagram's packets, or None to
leave it to pymavlink) carry the details; signed links use pymavlink. Pure functions and small
caches; no I/O. DEVNOTES "The compiled fast paths".
"""

from __future__ import annotations

import struct

__all__ = ["Codec", "split", "plain_dict"]

try:  # the CRC pymavlink itself uses when fastcrc is installed (our dependency)
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - the pure-Python CRC of the dialect
    _mcrf4xx = None

_HDR = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H").pack
MAGIC_V2 = 253


def plain_dict(msg) -> dict:
    """`msg.to_dict()` minus mavpackettype, bytes and tuples as lists (the endpoint's log form)."""
    d = msg.to_dict()
    d.pop("mavpackettype", None)
    for k, v in d.items():
        if isinstance(v, (bytes, bytearray, tuple)):
            d[k] = list(v)
    return d


def _lst(v):
    return list(v) if isinstance(v, (bytes, bytearray, tuple)) else v


def _txt(v):
    if isinstance(v, bytes):
        return v.decode(errors="backslashreplace").rstrip("\x00")
    return v


class _Spec:
    """Generated helpers of one message class."""

    __slots__ = ("cls", "msg_id", "name", "crc_extra", "extra", "size", "payload", "record",
                 "decode")

    def __init__(self, cls):
        self.cls = cls
        self.msg_id = cls.id
        self.name = cls.msgname
        self.crc_extra = cls.crc_extra
        self.extra = bytes([cls.crc_extra])
        self.size = cls.unpacker.size
        names = list(cls.fieldnames)
        types = dict(zip(names, cls.fieldtypes))
        wire = list(cls.ordered_fieldnames)
        alen = list(cls.array_lengths)
        pack_args, pos, where = [], 0, {}
        for k, fname in enumerate(wire):
            i = names.index(fname)
            n = alen[k]
            if types[fname] == "char" or n == 0:
                pack_args.append(f"a[{i}]")
                where[fname] = (pos, 0)
                pos += 1
            else:          # an array: its n items unpacked into the pack's arguments
                pack_args.append(f"*a[{i}]")
                where[fname] = (pos, n)
                pos += n
        rec_items, dec_items, decodable = [], [], True
        for i, fname in enumerate(names):
            p, n = where[fname]
            if types[fname] == "char":
                rec_items.append(f"{fname!r}: _txt(a[{i}])")
                decodable = False
            elif n:
                rec_items.append(f"{fname!r}: _lst(a[{i}])")
                if n == 1:
                    decodable = False
                dec_items.append(f"{fname!r}: [" + ", ".join(f"t[{p + j}]" for j in range(n))
                                 + "]")
            else:       # a number (struct.pack takes nothing else for a numeric field)
                rec_items.append(f"{fname!r}: a[{i}]")
                dec_items.append(f"{fname!r}: t[{p}]")
        # constructor defaults (MAVLink 2 extension fields): short argument tuples are filled in
        import inspect

        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
        defaults = tuple(p.default for p in params if p.default is not inspect.Parameter.empty)
        n_all = len(names)
        n_req = n_all - len(defaults)
        fill = (f"    if len(a) < {n_all}:\n        a = (*a, *_D[len(a) - {n_req}:])\n"
                if defaults else "")
        src = (f"def payload(a):\n{fill}    return _pack({', '.join(pack_args)})\n"
               f"def record(a):\n{fill}    return {{{', '.join(rec_items)}}}\n")
        if decodable:
            src += (f"def decode(b):\n"
                    f"    if len(b) < {self.size}:\n"
                    f"        b = b + bytes({self.size} - len(b))\n"
                    f"    t = _unpack(b[:{self.size}])\n"
                    f"    return {{{', '.join(dec_items)}}}\n")
        ns = {"_pack": cls.unpacker.pack, "_unpack": cls.unpacker.unpack, "_lst": _lst,
              "_txt": _txt, "_D": defaults}
        exec(compile(src, f"<fastlink {self.name}>", "exec"), ns)  # noqa: S102 - our own text
        self.payload = ns["payload"]
        self.record = ns["record"]
        self.decode = ns.get("decode")


class Codec:
    """Per-process cache of the generated helpers of a dialect module (below).

    pymavlink builds a message object per packet and decodes through several generic layers (about
    10-30 us a packet in our loops; docs/PERFORMANCE.md: 4-6 us encode, 5-11 us decode). The lockstep
    loop sends and receives a handful of known messages every 4 ms, so `Codec` generates, once
    per process, plain functions for them from the generated dialect's class attributes
    (`fieldnames`, `ordered_fieldnames`, `fieldtypes`, `array_lengths`, `unpacker`, `crc_extra`):
    the wire bytes are exactly pymavlink's (same struct, same trailing-zero truncation of MAVLink 2,
    same CRC with crc_extra), and the dictionaries are exactly what `msg.to_dict()` gives (minus
    `mavpackettype`, tuples and bytes as lists), so logs do not change. The tests hold both against
    pymavlink for every message of the dialect.

    - `Codec(mod)`: `payload(cls, args)` -> payload bytes of a message given its constructor
      arguments (fieldnames order); `record(cls, args)` -> the log dict of an outgoing message;
      `frame(payload, msg_id, crc_extra, seq, sysid, compid)` -> one unsigned MAVLink 2 packet;
      `decoder(msg_id)` -> function(payload bytes) -> the dict of a received message (None for
      messages with char fields: those go through pymavlink).
    - `split(data)` -> list of packets of one datagram: (msg_id, sysid, compid, payload, ok_crc, raw
      packet) for well-formed unsigned MAVLink 2 packets, or None when the datagram holds anything
      else (MAVLink 1, signed packets, garbage, a truncated packet): the caller then parses that
      datagram with pymavlink as before, so every odd case keeps pymavlink's semantics.

    Signing: only unsigned packets are handled here; a link with a signing key uses pymavlink. Pure
    functions and small caches; no I/O.
    """

    def __init__(self, mod):
        self.mod = mod
        self._specs: dict = {}
        self._by_id: dict = {}
        self.crc = _mcrf4xx
        if _mcrf4xx is None:  # pragma: no cover
            x25 = mod.x25crc
            self.crc = lambda data, init=0xFFFF: _x25(x25, data, init)

    def spec(self, cls) -> _Spec:
        s = self._specs.get(cls)
        if s is None:
            s = self._specs[cls] = _Spec(cls)
            self._by_id[s.msg_id] = s
        return s

    def spec_by_id(self, msg_id: int) -> _Spec | None:
        s = self._by_id.get(msg_id)
        if s is None:
            cls = self.mod.mavlink_map.get(msg_id)
            if cls is None:
                return None
            s = self.spec(cls)
        return s

    def frame(self, payload: bytes, msg_id: int, extra: bytes, seq: int, sysid: int,
              compid: int) -> bytes:
        """One unsigned MAVLink 2 packet: header, payload without trailing zeros (>= 1 byte),
        CRC-16/MCRF4XX over header[1:] + payload + crc_extra."""
        p = payload.rstrip(b"\x00") or payload[:1]
        body = _HDR.pack(MAGIC_V2, len(p), 0, 0, seq, sysid, compid, msg_id & 0xFFFF,
                         msg_id >> 16) + p
        return body + _CRC(self.crc(body[1:] + extra, 0xFFFF))

    def check(self, raw: bytes, extra: bytes) -> bool:
        """Whether a complete unsigned MAVLink 2 packet's CRC is right."""
        return self.crc(raw[1:-2] + extra, 0xFFFF) == (raw[-2] | (raw[-1] << 8))


def _x25(x25, data, init):  # pragma: no cover - without fastcrc
    c = x25()
    c.crc = init
    c.accumulate(data)
    return c.crc


def split(data: bytes):
    """The packets of one datagram as (msg_id, sysid, compid, payload, raw) if every byte belongs
    to a complete unsigned MAVLink 2 packet, else None (see Codec's doc). CRCs are not
    checked here (`Codec.check`)."""
    out = []
    n = len(data)
    off = 0
    while off < n:
        if data[off] != MAGIC_V2 or off + 12 > n:
            return None
        plen = data[off + 1]
        if data[off + 2]:                  # incompat flags: signed (or unknown) -> pymavlink
            return None
        end = off + 12 + plen
        if end > n:
            return None
        out.append((data[off + 7] | (data[off + 8] << 8) | (data[off + 9] << 16),
                    data[off + 5], data[off + 6], data[off + 10:end - 2], data[off:end]))
        off = end
    return out
