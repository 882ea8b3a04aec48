"""Link-fault sweep (the longer run on demand behind tests/wire/test_link_faults.py): the default
mission flown through the real processes (`aerotool fly`, lockstep) over a grid of loss and
latency, with and without the offboard's latency compensation, for several link seeds.

    python benchmarks/link_sweep.py [--loss 0,0.1,0.2,0.3] [--latency-ms 0,10,20,40]
                                    [--seeds 7,8] [--json OUT]

Each cell reports how many runs completed, how many aborted safely (Hold, no collision or hard
landing) and how many crashed, and the median force RMS error (% of f_d) and tangential RMS
error (mm) of the completed runs, as `aerotool review --json` computes them. The mission is
mission/wall.toml with a `[link]` section appended (loss and latency each way; the link seed
varies, the sensor seed stays the mission's). Nothing is asserted; this is for reading.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "aerotool.cli"]
CRASH = ("collision", "hard_landing")


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def fly(folder: Path, loss: float, latency_s: float, seed: int, compensate: bool) -> dict:
    """One run; its review summary reduced to outcome / kind / force / tangential."""
    base = (ROOT / "mission" / "wall.toml").read_text()
    name = f"sweep-{loss:g}-{latency_s * 1e3:g}ms-{seed}-{'c' if compensate else 'raw'}"
    text = base.replace('name = "wall"', f'name = "{name}"')
    if not compensate:
        text = text.replace("[controller]\n", "[controller]\nlatency_compensation = false\n")
    text += (f"\n[link]\nloss_fraction = {loss!r}\nlatency_s = {latency_s!r}\nseed = {seed}\n")
    mission = folder / f"{name}.toml"
    mission.write_text(text)
    log = folder / f"{name}.mcap"
    subprocess.run(CLI + ["fly", str(mission), "--log", str(log), "--quiet"], cwd=folder,
                   capture_output=True, text=True, timeout=600)
    r = subprocess.run(CLI + ["review", str(log), "--json"], capture_output=True, text=True,
                       timeout=300)
    s = json.loads(r.stdout)
    crashed = any(e["name"] in CRASH for e in s["events"])
    kind = "crashed" if crashed else ("completed" if s["completed"] else "held")
    f, tg = s.get("force"), s.get("tangential")
    return {"loss": loss, "latency_ms": latency_s * 1e3, "seed": seed, "compensated": compensate,
            "kind": kind, "outcome": s["outcome"],
            "force_rms_pct": f["rms_error_pct"] if f and kind == "completed" else None,
            "tangential_rms_mm": (tg["rms_error_m"] * 1e3 if tg and kind == "completed"
                                  else None)}


def _med(xs):
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loss", default="0,0.1,0.2,0.3", help="loss fractions, comma separated")
    ap.add_argument("--latency-ms", default="0,10,20,40", help="one-way latencies, ms")
    ap.add_argument("--seeds", default="7,8", help="link seeds")
    ap.add_argument("--json", default=None, help="write every run's numbers here")
    a = ap.parse_args(argv)
    losses, lats = _floats(a.loss), _floats(a.latency_ms)
    seeds = [int(x) for x in _floats(a.seeds)]
    runs = []
    with tempfile.TemporaryDirectory(prefix="aerotool-sweep-") as tmp:
        for compensate in (True, False):
            for lat in lats:
                if lat == 0 and not compensate:
                    continue                    # nothing to compensate
                for loss in losses:
                    for seed in seeds:
                        runs.append(fly(Path(tmp), loss, lat * 1e-3, seed, compensate))
                    cell = runs[-len(seeds):]
                    kinds = [r["kind"] for r in cell]
                    fr, tr = (_med(r["force_rms_pct"] for r in cell),
                              _med(r["tangential_rms_mm"] for r in cell))
                    print(f"{'compensated' if compensate else 'raw':<12} latency {lat:5g} ms  "
                          f"loss {loss:4.0%}  completed {kinds.count('completed')}/{len(cell)}  "
                          f"held {kinds.count('held')}  crashed {kinds.count('crashed')}  "
                          f"force {'-' if fr is None else f'{fr:.2f} %':>7}  "
                          f"tangential {'-' if tr is None else f'{tr:.2f} mm':>9}", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
