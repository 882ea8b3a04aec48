"""Cost of the run log (docs/PERFORMANCE.md rule 5): per-message write cost, file size, read and merge.

    python benchmarks/log_bench.py [--seconds 20]

Prints medians of three rounds. Compare with docs/PERFORMANCE.md: "MCAP write of one small JSON
message (json.dumps dominates) 12-15 us". The last block is what writing through mcap's public
API only costs (issue 13): `Writer.add_message` beside the bare record bytes a writer of its own
would append, and the chunk compression at zstd level 3 (mcap's Writer has no level option)
beside level 1.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import synthlog  # noqa: E402

from aerotool.runlog.log import LogWriter, merge, read_log  # noqa: E402

TRUTH = {"t_s": 1.234, "position_ned_m": [0.123456789, -0.2345678, -1.0012345],
         "velocity_ned_m_s": [0.01, 0.02, -0.03], "quaternion_wxyz": [0.999, 0.01, 0.02, 0.03],
         "body_rates_frd_rad_s": [0.1, 0.2, 0.3], "tool_tip_ned_m": [0.9, 0.0, -1.3],
         "tool_tip_velocity_ned_m_s": [0.0, 0.1, 0.0], "contact_force_ned_n": [-6.01, 0.2, 0.01],
         "h_m": -0.002, "surface_normal_ned": [-1.0, 0.0, 0.0], "in_contact": True,
         "collision": False, "body_contact_force_ned_n": [0.0, 0.0, 0.0],
         "ground_force_ned_n": [0.0, 0.0, 0.0], "saturated_steps": [0, 0, 0, 0]}
STATUS = {"t_s": 1.234, "phase": "force", "law": "force", "force_desired_n": 6.0,
          "force_normal_n": 6.013, "q_l_m": [0.1234, -0.0012], "q_d_m": [0.1240, 0.0],
          "nu": [0.01, -0.02, 0.0], "thrust_n": 15.2, "rates_sp_frd_rad_s": [0.01, -0.02, 0.0]}
ODOM = {"time_usec": 1234000, "frame_id": 1, "child_frame_id": 12, "x": 0.1, "y": 0.2,
        "z": -1.0, "q": [1.0, 0.0, 0.0, 0.0], "vx": 0.0, "vy": 0.0, "vz": 0.0, "rollspeed": 0.1,
        "pitchspeed": 0.2, "yawspeed": 0.0, "pose_covariance": [float("nan")] * 21,
        "velocity_covariance": [float("nan")] * 21, "reset_counter": 0, "estimator_type": 0,
        "quality": 100}


def _per_message_us(topic: str, msg: dict, n: int, folder: str) -> float:
    path = os.path.join(folder, "w.mcap")
    w = LogWriter(path)
    w.record(topic, 0, msg)
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        w.record(topic, k * 4_000_000, msg)
    dt = time.perf_counter() - t0
    w.close()
    return dt / n * 1e6


def _json_us(msg: dict, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        json.dumps(msg, separators=(",", ":"), allow_nan=False)
    return (time.perf_counter() - t0) / n * 1e6


def _add_message_us(data: bytes, n: int) -> tuple[float, float]:
    """us per message: mcap's Writer.add_message (chunked, nothing compressed in the loop), and
    the bare message record + index entry a writer outside the library's API would append."""
    from mcap.writer import CompressionType, Writer

    w = Writer(io.BytesIO(), compression=CompressionType.NONE, chunk_size=1 << 40)
    w.start()
    cid = w.register_channel("/x", "json", w.register_schema("x", "jsonschema", b"{}"))
    add = w.add_message
    t0 = time.perf_counter()
    for k in range(n):
        add(cid, k, data, k)
    official = (time.perf_counter() - t0) / n * 1e6
    buf, index, pack = io.BytesIO(), [], struct.Struct("<BQHIQQ").pack
    t0 = time.perf_counter()
    for k in range(n):
        index.append((k, buf.tell()))
        buf.write(pack(5, 22 + len(data), cid, 0, k, k))
        buf.write(data)
    bare = (time.perf_counter() - t0) / n * 1e6
    from aerotool.runlog.writer import ChunkWriter

    cw = ChunkWriter(io.BytesIO(), chunk_size=1 << 40)
    cw.start()
    cid = cw.register_channel("/x", "json", cw.register_schema("x", "jsonschema", b"{}"))
    add = cw.add_message
    t0 = time.perf_counter()
    for k in range(n):
        add(cid, k, data, k)
    ours = (time.perf_counter() - t0) / n * 1e6
    return official, bare, ours


def _chunk_payloads(path: str) -> list[bytes]:
    """The uncompressed chunk contents of an MCAP file (what the writer compressed)."""
    import zstandard
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        return [zstandard.decompress(r.data, r.uncompressed_size)
                for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]


def _compress_ms(chunks: list[bytes], level: int) -> tuple[float, int]:
    import zstandard

    fn = zstandard.ZstdCompressor(level=level).compress
    t0 = time.perf_counter()
    size = sum(len(fn(c)) for c in chunks)
    return (time.perf_counter() - t0) * 1e3, size


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=20000)
    args = ap.parse_args()
    n = args.messages
    with tempfile.TemporaryDirectory() as d:
        rows = []
        for name, topic, msg in (("/truth", "/truth", TRUTH), ("/offboard/status",
                                 "/offboard/status", STATUS),
                                 ("ODOMETRY (NaN covariances)", "/mavlink/out/ODOMETRY", ODOM)):
            w = statistics.median(_per_message_us(topic, msg, n, d) for _ in range(3))
            j = statistics.median(_json_us(TRUTH if topic == "/truth" else msg, n // 4)
                                  for _ in range(3)) if "NaN" not in name else float("nan")
            rows.append((name, w, j))
        print(f"{'message':<30} {'LogWriter.record us':>20} {'json.dumps alone us':>20}")
        for name, w, j in rows:
            print(f"{name:<30} {w:20.2f} " + (f"{j:20.2f}" if j == j else f"{'n/a (NaN)':>20}"))

        # a synthetic 25 s run (250 Hz truth + status + 50 Hz extras)
        t0 = time.perf_counter()
        exp = synthlog.write_run(os.path.join(d, "run.mcap"))
        t_write = time.perf_counter() - t0
        size = os.path.getsize(os.path.join(d, "run.mcap"))
        t0 = time.perf_counter()
        msgs = sum(1 for _ in read_log(os.path.join(d, "run.mcap")))
        t_read = time.perf_counter() - t0
        synthlog.write_run(os.path.join(d, "parts"), parts=True)
        t0 = time.perf_counter()
        res = merge([os.path.join(d, "parts", "plant.mcap"),
                     os.path.join(d, "parts", "offboard.mcap")], os.path.join(d, "m.mcap"))
        t_merge = time.perf_counter() - t0
        dur = exp["duration_s"]
        print(f"\nsynthetic run: {dur:g} s simulated, {msgs} messages, {size / 1e6:.2f} MB "
              f"({size / dur / 1e3:.0f} kB per simulated s, {size / msgs:.0f} B/message)")
        print(f"  generate + write  {t_write:6.2f} s  (includes the generator's own maths)")
        print(f"  read all          {t_read:6.2f} s  ({t_read / msgs * 1e6:.1f} us/message)")
        print(f"  merge two parts   {t_merge:6.2f} s  ({t_merge / res['messages'] * 1e6:.1f} "
              f"us/message)")
        # what the public API costs (issue 13)
        per_step = msgs / dur / 250.0
        truth = json.dumps(TRUTH, separators=(",", ":")).encode()
        rounds = [_add_message_us(truth, n) for _ in range(3)]
        off = statistics.median(r[0] for r in rounds)
        bare = statistics.median(r[1] for r in rounds)
        chunks = _chunk_payloads(os.path.join(d, "run.mcap"))
        raw = sum(len(c) for c in chunks)
        c3 = [_compress_ms(chunks, 3) for _ in range(3)]
        c1 = [_compress_ms(chunks, 1) for _ in range(3)]
        ms3, sz3 = statistics.median(c[0] for c in c3), c3[0][1]
        ms1, sz1 = statistics.median(c[0] for c in c1), c1[0][1]
        ours = statistics.median(r[2] for r in rounds)
        levels = {lv: min((_compress_ms(chunks, lv) for _ in range(3)), key=lambda c: c[0])
                  for lv in (-5, -1, 1, 2, 3, 6)}
        print(f"\nmcap public API only (issue 13), {per_step:.1f} messages per 4 ms step here:")
        print(f"  Writer.add_message      {off:6.2f} us/message   bare record + index "
              f"{bare:.2f} us: +{off - bare:.2f} us/message, +{(off - bare) * per_step:.1f} "
              f"us/step")
        print(f"  zstd level 3 (Writer)   {ms3 / dur:6.3f} ms per simulated s, {sz3 / dur / 1e3:.1f}"
              f" kB/s   level 1: {ms1 / dur:.3f} ms/s, {sz1 / dur / 1e3:.1f} kB/s "
              f"(+{(ms3 - ms1) / dur / 250 * 1e3:.1f} us/step; {raw / dur / 1e3:.0f} kB/s raw)")
        print(f"\nrunlog.writer.ChunkWriter (ours, on mcap.records; the default since issue 13):")
        print(f"  ChunkWriter.add_message {ours:6.2f} us/message   (official {off:.2f}: "
              f"{(off - ours) * per_step:.1f} us/step less)")
        print("  zstd level   ms per simulated s   kB per simulated s   us per 4 ms step")
        for lv, (ms, sz) in levels.items():
            print(f"  {lv:10d}   {ms / dur:18.3f}   {sz / dur / 1e3:18.1f}   "
                  f"{ms / dur / 250 * 1e3:16.2f}")
    print("\nPERFORMANCE.md reference: MCAP write of one small JSON message 12-15 us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
