"""A/B of `aerotool fly` (lockstep, full log): this checkout against another source tree, with
the bare pymavlink pair (aerotool.benchpair) as the floor, all interleaved round by round.

    python benchmarks/ab_fly.py BASE_TREE [--rounds 5] [--mission mission/wall.toml]

BASE_TREE: a copy of the sources to compare with (e.g. `git archive <commit> | tar -x -C DIR`);
its fly runs with PYTHONPATH=BASE_TREE (its first run compiles its numba cache). Prints per
round the RTF of base, this tree and the pair, and the medians of the per-round ratios.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from aerotool.bench import _fly, _pair, _summarise


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--mission", default=str(Path(__file__).resolve().parents[1] / "mission"
                                             / "wall.toml"))
    args = ap.parse_args()
    mission = Path(args.mission).resolve()
    base = str(Path(args.base).resolve())
    rows = []
    with tempfile.TemporaryDirectory(prefix="aerotool-ab-") as d:
        _fly(mission, d, {"PYTHONPATH": base}, "warm-base")          # compile / warm caches
        for k in range(args.rounds):
            a = _summarise(_fly(mission, d, {"PYTHONPATH": base}, f"base{k}"))
            b = _summarise(_fly(mission, d, {}, f"new{k}"))
            p = _pair(mission, b["steps"])
            rows.append((a, b, p))
            print(f"round {k}: base RTF {a['rtf']:5.1f} (cpu plant {a['cpu_us_per_step']['plant']:.0f}"
                  f" offboard {a['cpu_us_per_step']['offboard']:.0f} us)   new {b['rtf']:5.1f} "
                  f"(cpu {b['cpu_us_per_step']['plant']:.0f} / {b['cpu_us_per_step']['offboard']:.0f}"
                  f" us)   pair {p['rtf']:5.1f}", flush=True)
    med = statistics.median
    print(f"median: base/pair {med(a['rtf'] / p['rtf'] for a, _b, p in rows):.2f}  new/pair "
          f"{med(b['rtf'] / p['rtf'] for _a, b, p in rows):.2f}  new/base "
          f"{med(b['rtf'] / a['rtf'] for a, b, _p in rows):.2f}   CPU per step plant base "
          f"{med(a['cpu_us_per_step']['plant'] for a, _b, _p in rows):.0f} new "
          f"{med(b['cpu_us_per_step']['plant'] for _a, b, _p in rows):.0f} us, offboard base "
          f"{med(a['cpu_us_per_step']['offboard'] for a, _b, _p in rows):.0f} new "
          f"{med(b['cpu_us_per_step']['offboard'] for _a, b, _p in rows):.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
