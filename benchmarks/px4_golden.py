"""The autopilot replica against PX4's own outputs: golden-vector conformance (issue 23).

    python benchmarks/px4_golden.py [DIR] [--json]

DIR (default ../shared/px4_golden beside the repository) holds golden files in the format of
its README. Every row runs through the replica's own functions (sitl_plant.px4_conformance),
compiled (numba) in this process and interpreted (AEROTOOL_NUMBA=0, read at import) in a child
process. Prints per file rows, passed, failed, the classified rows per class and the worst
|err| with its row, for both passes; --json prints one JSON object keyed by file name (the
compiled pass; the interpreted one under "interpreted"). Exit 0 only when no row failed in
either pass and no file has more than 1 % of its rows classified; 1 otherwise; 2 (one line) for
a missing DIR or a malformed file.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_DIR = ROOT.parent / "shared" / "px4_golden"
CLASSIFIED_MAX_SHARE = 0.01
"""Issue 23: classified rows at most 1 % of a file."""
_CHILD = "--interpreted-pass"


def _plain(res: dict) -> dict:
    """check_file's result as JSON-able values (a non-finite worst error as null)."""
    w = float(res["worst_abs"])
    return {"rows": res["rows"], "passed": res["passed"], "failed": res["failed"],
            "classified": dict(res["classified"]),
            "worst_abs": w if math.isfinite(w) else None,
            "worst_row": res["worst_row"], "worst_column": res["worst_column"],
            "failed_rows": list(res["failed_rows"]),
            "classified_rows": {k: list(v) for k, v in res["classified_rows"].items()}}


def _run(directory: Path) -> dict:
    sys.path.insert(0, str(ROOT))
    from aerotool.sitl_plant import px4_conformance as C

    return {name: _plain(r) for name, r in C.check_dir(directory).items()}


def _interpreted(directory: Path) -> dict:
    env = dict(os.environ, AEROTOOL_NUMBA="0")
    p = subprocess.run([sys.executable, __file__, str(directory), _CHILD], env=env,
                       capture_output=True, text=True)
    if p.returncode != 0:
        msg = (p.stderr.strip().splitlines() or ["no output"])[-1]
        raise _Fail(p.returncode, f"the interpreted pass failed: {msg}")
    return json.loads(p.stdout)


class _Fail(Exception):
    def __init__(self, code, msg):
        super().__init__(msg)
        self.code = code


def _problems(name: str, r: dict) -> list[str]:
    out = []
    if r["failed"]:
        out.append(f"{name}: {r['failed']} row(s) failed: {r['failed_rows'][:10]}"
                   + (" ..." if r["failed"] > 10 else ""))
    n_cls = sum(r["classified"].values())
    if r["rows"] and n_cls > CLASSIFIED_MAX_SHARE * r["rows"]:
        out.append(f"{name}: {n_cls} of {r['rows']} rows classified, more than "
                   f"{CLASSIFIED_MAX_SHARE:.0%}")
    return out


def _table(title: str, results: dict) -> list[str]:
    lines = [title, f"  {'file':<22}{'rows':>6}{'passed':>8}{'failed':>8}  "
                    f"{'worst |err| (data row from 0, column)':<58}classified"]
    for name, r in results.items():
        cls = ", ".join(f"{k} {v}" for k, v in sorted(r["classified"].items())) or "-"
        w = r["worst_abs"]
        worst = "-" if r["worst_row"] is None else (
            f"{w:.3g} (row {r['worst_row']}, {r['worst_column']})" if w is not None
            else f"NaN mismatch (row {r['worst_row']}, {r['worst_column']})")
        lines.append(f"  {name:<22}{r['rows']:>6}{r['passed']:>8}{r['failed']:>8}  {worst:<58}"
                     f"{cls}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", nargs="?", default=str(DEFAULT_DIR),
                    help="the golden files (default ../shared/px4_golden beside the repository)")
    ap.add_argument("--json", action="store_true", help="one JSON object keyed by file name")
    ap.add_argument(_CHILD, action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    directory = Path(args.dir).resolve()
    try:
        if args.interpreted_pass:
            print(json.dumps(_run(directory)))
            return 0
        compiled = _run(directory)
        interpreted = _interpreted(directory)
    except _Fail as e:
        print(f"px4_golden: {e}", file=sys.stderr)
        return e.code
    except Exception as e:                  # GoldenFormatError and unreadable files
        from aerotool.sitl_plant.px4_conformance import GoldenFormatError

        if isinstance(e, (GoldenFormatError, OSError)):
            print(f"px4_golden: {e}", file=sys.stderr)
            return 2
        raise
    from aerotool.mission import jit

    same = all(interpreted.get(n, {}).get(k) == compiled[n][k]
               for n in compiled for k in ("rows", "passed", "failed", "classified"))
    problems = [] if same else ["the compiled and interpreted passes differ"]
    for name in compiled:
        problems += _problems(name, compiled[name])
        problems += [f"interpreted: {p}" for p in _problems(name, interpreted.get(name,
                                                                                 compiled[name]))]
    if args.json:
        out = {}
        for name, r in compiled.items():
            out[name] = {k: r[k] for k in ("rows", "passed", "failed", "classified",
                                           "worst_abs", "worst_row", "worst_column")}
            i = interpreted.get(name, {})
            out[name]["interpreted"] = {k: i.get(k) for k in ("rows", "passed", "failed",
                                                              "classified", "worst_abs")}
        print(json.dumps(out, indent=1))
    else:
        from aerotool.sitl_plant.px4_conformance import CLASSES, TOL_ABS, TOL_REL

        print(f"PX4 golden vectors in {directory}: a value passes at |err| <= {TOL_ABS:g} or "
              f"<= {TOL_REL:g} |golden|")
        mode = "compiled (numba)" if jit.ENABLED else "compiled pass interpreted (AEROTOOL_NUMBA=0)"
        print("\n".join(_table(mode, compiled)))
        if same:
            print("interpreted (AEROTOOL_NUMBA=0): the same rows pass, fail and are classified")
        else:
            print("\n".join(_table("interpreted (AEROTOOL_NUMBA=0): DIFFERS", interpreted)))
        used = sorted({c for r in compiled.values() for c in r["classified"]})
        for c in used:
            print(f"class {c}: {CLASSES[c]}")
        for p in problems:
            print(f"FAIL {p}")
        print("PASS" if not problems else "FAIL")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
