"""sha256 of the /truth and /offboard/status payloads of missions, in process and over the wire.

A refactoring check (issue 24: the named state must leave every record bit-identical): run it
before and after, with AEROTOOL_NUMBA=0 and without, and compare the printed lines.

    .venv/bin/python benchmarks/state_hashes.py [--wire] [--inprocess] MISSION.toml ...

Each message is hashed as its log time (ns) and its JSON payload re-serialised by orjson
(shortest round-trip floats: two payloads hash alike only if every number is the same double).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import orjson

TOPICS = ("/truth", "/offboard/status")


def log_hashes(path) -> dict:
    from aerotool.runlog.reader import read_log

    h = {t: hashlib.sha256() for t in TOPICS}
    n = {t: 0 for t in TOPICS}
    for m in read_log(path, TOPICS):
        h[m.topic].update(m.t_ns.to_bytes(8, "little", signed=True))
        h[m.topic].update(orjson.dumps(m.message, option=orjson.OPT_SORT_KEYS))
        n[m.topic] += 1
    return {t: (h[t].hexdigest()[:16], n[t]) for t in TOPICS}


def inprocess(mission_path: str, out: Path) -> dict:
    from aerotool.inprocess import fly_in_process
    from aerotool.mission.model import load_mission
    from aerotool.runlog.log import LogWriter

    m = load_mission(mission_path)
    with LogWriter(out) as w:
        fly_in_process(m, recorder=w, keep=False)
    return log_hashes(out)


def wire(mission_path: str, out: Path) -> dict:
    exe = Path(sys.executable).with_name("aerotool")
    r = subprocess.run([str(exe), "fly", mission_path, "--log", str(out), "--quiet"],
                       capture_output=True, text=True)
    if not out.exists():
        raise SystemExit(f"aerotool fly {mission_path}: no log (exit {r.returncode}): "
                         f"{r.stderr.strip()[-400:]}")
    return log_hashes(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("missions", nargs="+")
    ap.add_argument("--wire", action="store_true", help="over the wire (aerotool fly --log)")
    ap.add_argument("--inprocess", action="store_true", help="in process (fly_in_process)")
    a = ap.parse_args()
    modes = [m for m, on in (("inprocess", a.inprocess), ("wire", a.wire)) if on] or \
        ["inprocess", "wire"]
    numba = os.environ.get("AEROTOOL_NUMBA", "1")
    with tempfile.TemporaryDirectory() as d:
        for mp in a.missions:
            for mode in modes:
                out = Path(d) / f"{Path(mp).stem}_{mode}.mcap"
                res = (inprocess if mode == "inprocess" else wire)(mp, out)
                line = "  ".join(f"{t} {h} ({n})" for t, (h, n) in res.items())
                print(f"NUMBA={numba} {mode:9s} {Path(mp).stem:16s} {line}", flush=True)


if __name__ == "__main__":
    main()
