"""`aerotool sweep SWEEP.toml`: many missions, on every core or a Dask cluster, into one table;
`aerotool sweep review DIR`: what the table says.

    aerotool sweep SWEEP.toml [--out DIR] [--workers N] [--scheduler tcp://HOST:PORT] [--wire]
                              [--keep-logs] [--retry-errors] [--time-limit S]
    aerotool sweep review DIR [--plots PLOTDIR] [--metric NAME]

The file, the table, resuming: README "Sweeps"; the rooms (spec, metrics, runner, pool, table,
review) and the exit codes: docs/DEVNOTES.md "Sweeps".
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

FLUSH_S = 2.0
"""The table is rewritten at most this often while the sweep runs (and after the first row)."""


def add_arguments(p) -> None:
    p.add_argument("sweep", metavar="SWEEP.toml|review",
                   help="the sweep file; or `review` followed by a sweep's output directory")
    p.add_argument("dir", nargs="?", metavar="DIR", help="(review) the sweep's output directory")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="output directory (default: sweeps/<sweep name>)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="a Dask distributed scheduler, e.g. tcp://127.0.0.1:8786 (needs the "
                        "cluster extra)")
    p.add_argument("--wire", action="store_true",
                   help="fly each run as `aerotool fly` (two processes over MAVLink) instead of "
                        "in process")
    p.add_argument("--keep-logs", action="store_true",
                   help="write each run's MCAP to DIR/logs/<run id>.mcap (with --scheduler: "
                        "the workers write that path, so it must be one they share)")
    p.add_argument("--retry-errors", action="store_true",
                   help="fly again the runs whose row is an error (default: keep them)")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="wall-clock limit of one run, s (default: the sweep file's "
                        "time_limit_s, else 120)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--plots", metavar="PLOTDIR", default=None,
                   help="(review) write the maps as PNG files here")
    p.add_argument("--metric", default=None,
                   help="(review) the metric mapped beside the outcome (default max_nu_rad_s)")


class _Progress:
    """A one-line progress bar with rate and ETA on a terminal (stderr); silent otherwise."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.enabled = total, enabled
        self.done = self.errors = 0
        self.t_first = time.monotonic()
        self.last = 0.0

    def update(self, row: dict) -> None:
        self.done += 1
        self.errors += row.get("outcome") == "error"
        now = time.monotonic()
        if self.done == 1:
            self.t_first = now                    # the rate from here: workers up and warm
        if self.enabled and (now - self.last > 0.2 or self.done == self.total):
            self.last = now
            el = now - self.t_first
            per_s = (self.done - 1) / el if el > 0 else 0.0
            rate = per_s * 60
            eta = (self.total - self.done) / per_s if per_s > 0 else 0.0
            w = 30
            fill = int(w * self.done / self.total) if self.total else w
            sys.stderr.write(f"\r[{'#' * fill}{'.' * (w - fill)}] {self.done}/{self.total} "
                             f"{rate:.0f} runs/min  ETA {_dur(eta)}"
                             + (f"  errors {self.errors}" if self.errors else "") + "   ")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.done:
            sys.stderr.write("\n")


def _dur(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def _inprocess_check(m, source: str) -> None:
    """What fly_in_process refuses, refused up front (a usage error, nothing flown)."""
    from aerotool.sweep.spec import SweepError

    if not m.sensors.force_sensor:
        raise SweepError(f"{source}: [sensors] force_sensor = false: the offboard refuses to fly "
                         f"without it; sweep with --wire to see that")


def run(args) -> int:
    if args.sweep == "review":
        from aerotool.sweep.review import review

        if not args.dir:
            from aerotool.errors import UsageError
            raise UsageError("review: expected the sweep's output directory: "
                             "aerotool sweep review DIR")
        return review(args.dir, plots=args.plots, metric=args.metric)
    from aerotool.errors import UsageError

    if args.dir is not None:
        raise UsageError(f"unexpected argument {args.dir!r} after the sweep file (the output "
                         f"directory is --out DIR)")
    for flag, value in (("--plots", args.plots), ("--metric", args.metric)):
        if value is not None:
            raise UsageError(f"{flag} is for `aerotool sweep review DIR`")
    return sweep(args)


def sweep(args, on_row=None) -> int:
    """The sweep (module doc). on_row(row): also called for every new row (tests)."""
    from aerotool.errors import UsageError
    from aerotool.sweep import table
    from aerotool.sweep.pool import DaskPool, LocalPool
    from aerotool.sweep.spec import load_sweep
    from aerotool.runlog.writer import aerotool_version

    sw = load_sweep(args.sweep)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: expected at least 1, got {args.workers}")
    if args.time_limit is not None and not args.time_limit > 0:
        raise UsageError(f"--time-limit: expected seconds > 0, got {args.time_limit:g}")
    if args.scheduler is not None and args.workers is not None:
        raise UsageError("--workers is for local runs; a Dask cluster has its own workers")
    mode = "wire" if args.wire else "inprocess"
    tasks = sw.tasks(mode, check=None if args.wire else _inprocess_check)
    limit = args.time_limit or sw.time_limit_s
    out = Path(args.out) if args.out else Path("sweeps") / sw.name
    out.mkdir(parents=True, exist_ok=True)
    path = out / table.RESULTS
    definition = sw.definition()
    axis_values = {a.key: [t.point[a.key] for t in tasks] for a in sw.axes}

    rows: dict[str, dict] = {}
    extra = []                                    # old rows of runs not in this sweep
    if path.exists():
        try:
            old, old_def, _ver, cols = table.read(path)
        except Exception as e:  # noqa: BLE001 - pyarrow's errors: a damaged file
            raise UsageError(f"{path}: cannot read the results ({e}); move it away or use "
                             f"another --out") from None
        old_keys = [a["key"] for a in (old_def or {}).get("axes", [])]
        if old_keys != list(sw.keys):
            raise UsageError(f"{path}: holds another sweep (axes {', '.join(old_keys) or 'none'})"
                             f"; use another --out")
        ids = {t.run_id for t in tasks}
        for r in old:
            if r["run_id"] in ids:
                if not (args.retry_errors and r["outcome"] == "error"):
                    rows[r["run_id"]] = r
            else:
                extra.append(r)
        for r in extra:
            for k in sw.keys:
                axis_values[k].append(r.get(k))
    sch = table.schema(sw.keys, axis_values, definition, aerotool_version())
    by_id = {t.run_id: t for t in tasks}
    todo = []
    for t in tasks:
        if t.run_id in rows:
            continue
        d = t.as_dict()
        d["time_limit_s"] = limit
        if args.keep_logs:
            (out / "logs").mkdir(exist_ok=True)
            d["log_path"] = str(out / "logs" / f"{t.run_id}.mcap")
        todo.append(d)
    pool = (DaskPool(args.scheduler) if args.scheduler else LocalPool(args.workers))
    interactive = sys.stderr.isatty() and not args.quiet
    print(f"aerotool sweep: {sw.name}: {len(tasks)} runs ({len(tasks) // len(sw.seeds)} points x "
          f"{len(sw.seeds)} seeds), {len(rows)} already in {path}, {len(todo)} to fly "
          f"({mode}, {pool.describe})", file=sys.stderr)

    def all_rows():
        return [rows[t.run_id] for t in tasks if t.run_id in rows] + extra

    progress = _Progress(len(todo), interactive)
    last = [0.0]

    def got(row: dict) -> None:
        t = by_id[row["run_id"]]
        full = {"run_id": t.run_id, "point": t.index, **t.point, "seed": t.seed,
                "feasibility": t.feasibility}
        full.update({k: v for k, v in row.items() if k != "run_id"})
        rows[t.run_id] = full
        progress.update(full)
        if on_row is not None:
            on_row(full)
        now = time.monotonic()
        if now - last[0] > FLUSH_S or progress.done == 1:
            table.write(path, all_rows(), sch)
            last[0] = now

    t0 = time.monotonic()
    try:
        pool.run(todo, got)
    except KeyboardInterrupt:
        progress.close()
        table.write(path, all_rows(), sch)
        print(f"aerotool sweep: interrupted: {len(rows)} of {len(tasks)} runs in {path}; the "
              f"same command flies the rest", file=sys.stderr)
        return 130
    except RuntimeError as e:
        progress.close()
        table.write(path, all_rows(), sch)
        print(f"aerotool sweep: {e}; {len(rows)} of {len(tasks)} runs in {path}",
              file=sys.stderr)
        return 1
    progress.close()
    table.write(path, all_rows(), sch)
    el = time.monotonic() - t0
    counts: dict[str, int] = {}
    for t in tasks:
        o = rows.get(t.run_id, {}).get("outcome", "missing")
        counts[o] = counts.get(o, 0) + 1
    rate = f", {len(todo) / el * 60:.0f} runs/min" if todo and el > 0 else ""
    print(f"aerotool sweep: {path}: {len(tasks)} runs: "
          + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
          + f"; {el:.1f} s{rate}", file=sys.stderr)
    return 1 if counts.get("error") or counts.get("missing") else 0
