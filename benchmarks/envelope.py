"""The envelope table (issue 22): `aerotool check`'s verdict against the outcome of every mission
of an envelope sweep, through both rate controllers, and the two figures.

    aerotool sweep mission/sweeps/envelope.toml --out sweeps/envelope
    python benchmarks/envelope.py sweeps/envelope [--markdown docs/envelope.md]

The verdict is computed now, by this checkout's mission.feasibility, from each run's mission
(the sweep file regenerates them; a run whose mission changed since it flew is "missing": fly the
sweep again). A run passes when it completed and review's verdict holds (true force RMS <= 2 %
of f_d, tangential RMS <= 5 mm: aerotool.review). The figures:
  - "ok but not passed": check said a plain ok and the flight did not pass (goal 0);
  - "paper completes, px4 does not": the same case completed with rate_controller = "paper"
    and not with "px4" (goal 0; check's verdict on the px4 run beside it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FORCE_BAR_PCT = 2.0
TANGENTIAL_BAR_MM = 5.0
RC_KEY = "plant.rate_controller"


def passed(row: dict) -> bool:
    f, t = row.get("true_force_rms_pct"), row.get("tangential_rms_mm")
    return (row.get("outcome") == "completed" and f is not None and t is not None
            and f <= FORCE_BAR_PCT and t <= TANGENTIAL_BAR_MM)


def _verdict_short(v: str) -> str:
    """The verdict for the table: ok, or the first finding's first key and its text, shortened."""
    if v == "ok":
        return "ok"
    kind, _, rest = v.partition(": ")
    items = rest.split(" | ")
    keys, _, text = items[0].partition(": ")
    more = f" (+{len(items) - 1} more)" if len(items) > 1 else ""
    key = keys.split(", ")[0] + (", ..." if ", " in keys else "")
    text = text if len(text) <= 150 else text[:147] + "..."
    return ("refused: " if kind == "impossible" else "warning: ") + f"{key}: {text}{more}"


def rows_with_verdicts(out_dir: Path):
    """[(case, rate controller, verdict, row)] of a finished envelope sweep, in the file's order."""
    from aerotool.sweep import table
    from aerotool.sweep.spec import load_sweep, verdict
    from aerotool.mission.feasibility import assess
    from aerotool.mission.model import parse_mission

    rows, definition, _ver, _cols = table.read(out_dir / table.RESULTS)
    by_id = {r["run_id"]: r for r in rows}
    sw = load_sweep(definition["path"])
    out = []
    for t in sw.tasks():
        m = parse_mission(t.mission_text, t.source)
        row = by_id.get(t.run_id, {"outcome": "missing", "reason": "not flown with this mission"})
        out.append((t.point.get("case", str(t.index)), t.point.get(RC_KEY, "px4"),
                    verdict(assess(m)), row))
    return out


def figures(entries):
    ok_not_passed = [(c, rc) for c, rc, v, r in entries if v == "ok" and not passed(r)]
    done = {(c, rc): r.get("outcome") == "completed" for c, rc, _v, r in entries}
    paper_not_px4 = sorted({c for (c, rc), ok in done.items()
                            if rc == "paper" and ok and not done.get((c, "px4"), True)})
    return ok_not_passed, paper_not_px4


def _num(x, fmt):
    return "" if x is None else format(x, fmt)


def markdown(entries) -> str:
    ok_np, paper_np = figures(entries)
    refused_np = [c for c in paper_np if any(
        c_ == c and rc == "px4" and v.startswith("impossible") for c_, rc, v, _r in entries)]
    lines = ["| case | rate loop | check | outcome | pass | force RMS % | tangential mm | "
             "max tilt deg |", "|---|---|---|---|---|---|---|---|"]
    for c, rc, v, r in entries:
        why = r.get("reason") or ""
        out = r.get("outcome", "") + (f": {why[9:].split(' (')[0][:70]}" if why.startswith(
            "aborted") else "")
        lines.append(f"| {c} | {rc} | {_verdict_short(v).replace('|', '/')} | "
                     f"{out.replace('|', '/')} | {'yes' if passed(r) else 'no'} | "
                     f"{_num(r.get('true_force_rms_pct'), '.2f')} | "
                     f"{_num(r.get('tangential_rms_mm'), '.1f')} | "
                     f"{_num(r.get('max_tilt_deg'), '.1f')} |")
    n = len(entries)
    n_ok = sum(1 for _c, _rc, v, _r in entries if v == "ok")
    n_pass = sum(1 for *_x, r in entries if passed(r))
    conf = {}
    for _c, _rc, v, r in entries:
        k = v.split(":")[0]
        conf.setdefault(k, [0, 0])[0 if passed(r) else 1] += 1
    names = {"ok": "ok", "risky": "warning", "impossible": "refused"}
    head = [f"{n} runs: check ok {n_ok}, passed {n_pass}. check's verdict against the flight: "
            + "; ".join(f"{names[k]} {conf[k][0] + conf[k][1]} ({conf[k][0]} passed, "
                        f"{conf[k][1]} did not)" for k in ("ok", "risky", "impossible")
                        if k in conf) + ".",
            "",
            f"- **check said ok and the flight did not pass: {len(ok_np)}**"
            + (": " + ", ".join(f"{c} ({rc})" for c, rc in ok_np) if ok_np else ""),
            f"- **the paper law completes and the PX4 loop does not: {len(paper_np)}**"
            + (": " + ", ".join(paper_np) if paper_np else "")
            + (f" (check refuses {len(refused_np)} of them through PX4's loop: "
               + ", ".join(refused_np) + ")" if refused_np else ""), ""]
    return "\n".join(head + lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", help="the envelope sweep's output directory")
    ap.add_argument("--markdown", metavar="FILE", default=None,
                    help="also write the table into FILE between the envelope-table markers")
    args = ap.parse_args(argv)
    entries = rows_with_verdicts(Path(args.dir))
    text = markdown(entries)
    print(text)
    ok_np, paper_np = figures(entries)
    print(f"ok_but_not_passed {len(ok_np)}")
    print(f"paper_completes_px4_not {len(paper_np)}")
    if args.markdown:
        p = Path(args.markdown)
        doc = p.read_text(encoding="utf-8")
        a, b = "<!-- envelope-table -->", "<!-- /envelope-table -->"
        if a in doc and b in doc:
            doc = doc[:doc.index(a) + len(a)] + "\n" + text + doc[doc.index(b):]
            p.write_text(doc, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
