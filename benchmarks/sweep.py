"""How many runs a minute `aerotool sweep` flies: the default mission (mission/wall.toml, in
process, metrics included: exactly what a sweep row costs), on 1 and 2 local workers and on a
Dask cluster of 2 worker processes (distributed.LocalCluster, processes=True, 1 thread each).

    python benchmarks/sweep.py [--runs N] [--json OUT]

Each configuration flies N runs (seeds 1..N) through the same pool code as `aerotool sweep`
(aerotool.sweep.pool) and reports the steady rate (rows after the first, over the time from the
first row to the last: workers up and warm) and the rate over the whole call (with the start of
the workers: spawn, imports, numba's cache, the warm-up run; for Dask, not the cluster's start).
Each row's CPU time (cpu_s) gives the rate the cores would give if nothing else ran on them
(cores x 60 s / the median CPU time a run): the wall-clock rates depend on what else the machine
is doing, and the load average is printed before and after. Issue 15's target: >= 1,000 runs/min
on the 2-core machine. Nothing is asserted; for reading.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def tasks(n: int) -> list[dict]:
    from aerotool.sweep.spec import load_sweep

    sw_text = f'base = "wall.toml"\nseeds = {n}\n[axes]\n"controller.force_desired_n" = [6.0]\n'
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "bench.toml"
        p.write_text(sw_text)
        out = []
        for t in load_sweep(p).tasks():
            dd = t.as_dict()
            dd["time_limit_s"] = 120.0
            out.append(dd)
    return out


def measure(pool, todo) -> dict:
    times, outcomes, cpu = [], {}, []
    t0 = time.monotonic()

    def got(row):
        times.append(time.monotonic())
        if row.get("cpu_s") is not None:
            cpu.append(row["cpu_s"])
        outcomes[row["outcome"]] = outcomes.get(row["outcome"], 0) + 1

    pool.run(todo, got)
    total = time.monotonic() - t0
    steady = ((len(times) - 1) / (times[-1] - times[0]) * 60
              if len(times) > 1 and times[-1] > times[0] else None)
    return {"runs": len(times), "outcomes": outcomes, "total_s": total,
            "runs_per_min_total": len(times) / total * 60, "runs_per_min_steady": steady,
            "first_row_s": times[0] - t0 if times else None,
            "cpu_s_median": statistics.median(cpu) if cpu else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=300)
    ap.add_argument("--json", default=None)
    ap.add_argument("--no-dask", action="store_true")
    a = ap.parse_args()
    from aerotool.sweep.pool import DaskPool, LocalPool

    todo = tasks(a.runs)
    # one run in this process, for scale (warm)
    from aerotool.sweep.runner import run_task
    run_task(todo[0])
    t = time.monotonic()
    for x in todo[:10]:
        run_task(x)
    single = (time.monotonic() - t) / 10
    results = {"single_run_s_in_this_process": single}
    print(f"one run (default mission, metrics) in process: {single * 1e3:.0f} ms "
          f"({60 / single:.0f} runs/min on one core)")
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    for name, pool in (("local, 1 worker", LocalPool(1)), ("local, 2 workers", LocalPool(2))):
        r = measure(pool, todo)
        results[name] = r
        print(f"{name:<22} {r['runs_per_min_steady']:7.0f} runs/min steady, "
              f"{r['runs_per_min_total']:7.0f} with the start ({r['total_s']:.1f} s, first row "
              f"after {r['first_row_s']:.1f} s) {r['outcomes']}; median CPU "
              f"{r['cpu_s_median'] * 1e3:.0f} ms a run")
    n = os.cpu_count() or 1
    cpu1 = results["local, 1 worker"]["cpu_s_median"]
    results["cpu_bound_runs_per_min"] = n * 60 / cpu1
    print(f"CPU-bound capacity on {n} free cores: {n * 60 / cpu1:.0f} runs/min "
          f"({n} x 60 s / the 1-worker median CPU time a run)")
    if not a.no_dask:
        from distributed import LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            pool = DaskPool(cluster.scheduler_address)
            measure(pool, todo[:8])                          # the workers' imports and caches
            r = measure(pool, todo)
            results["dask, 2 workers"] = r
            print(f"{'dask, 2 workers':<22} {r['runs_per_min_steady']:7.0f} runs/min steady, "
                  f"{r['runs_per_min_total']:7.0f} over the call ({r['total_s']:.1f} s) "
                  f"{r['outcomes']}; median CPU {r['cpu_s_median'] * 1e3:.0f} ms a run")
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
