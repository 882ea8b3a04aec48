"""`aerotool bench [MISSION]`: how fast a mission flies, measured, beside docs/PERFORMANCE.md's figures.

It prints fly's lockstep RTF, a profile run's CPU split, the in-process core, the floor of
issue 13 (`aerotool.benchpair`, interleaved with the fly runs) and a cold-cache start-up; the
processes report through `wire.perf`, never into the log. Nothing is asserted. What each
number is: DEVNOTES "aerotool/" (`aerotool.bench`) and "aerotool bench's floor".
"""

from __future__ import annotations

import sys

# docs/PERFORMANCE.md (measured on this kind of 2-core machine) and the peers it quotes
REFERENCE = {
    "pymavlink pair over UDP, numba maths, one vCPU (floor)": "RTF ~30",
    "the same pair in C": "RTF 117-295",
    "one process, no encoding, numba (what a sweep can use)": "RTF ~980",
    "plain-Python maths in the loop": "RTF ~20",
    "RotorPy + PX4 SITL lockstep": "RTF ~12",
    "gym-pybullet-drones (one drone)": "RTF 15-17",
    "PX4 + Gazebo": "RTF 6-10",
}
PARTS_REF_US = {
    "encode": "4-6 per message (pymavlink)",
    "decode": "5-11 per message (pymavlink)",
    "socket": "13 per round trip, same vCPU",
    "log": "12-15 per message (json.dumps)",
    "core": "plant 1.9 (numba) / 51 (Python); controller 2 / 10",
}
TARGETS = {"fly_rtf": 25.0, "startup_s": 1.5, "inprocess_rtf": 300.0, "rss_mb": 200.0,
           "ratio": 2.0}


def add_arguments(p) -> None:
    p.add_argument("mission", nargs="?", help="mission TOML file (default: mission/wall.toml)")
    p.add_argument("--rounds", type=int, default=3,
                   help="aerotool fly runs for the RTF median (default 3)")
    p.add_argument("--no-profile", action="store_true", help="skip the per-part profile run")
    p.add_argument("--no-cold", action="store_true",
                   help="skip the cold-cache start-up run (it compiles the kernels once)")
    p.add_argument("--no-inprocess", action="store_true", help="skip the in-process runs")
    p.add_argument("--no-pair", action="store_true",
                   help="skip the bare pymavlink pair (the floor fly is compared with)")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")


def _fly(mission_path, folder, env_extra: dict, tag: str) -> dict:
    """One `aerotool fly` with statistics; returns the parsed per-process records."""
    import json
    import os
    import subprocess
    from pathlib import Path

    stats_dir = Path(folder) / f"stats-{tag}"
    log = Path(folder) / f"{tag}.mcap"
    env = dict(os.environ, AEROTOOL_STATS=str(stats_dir), **env_extra)
    env.pop("AEROTOOL_PROFILE", None) if "AEROTOOL_PROFILE" not in env_extra else None
    cmd = [sys.executable, "-m", "aerotool.cli", "fly", str(mission_path), "--log", str(log),
           "--quiet"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900, cwd=folder)
    recs = {}
    for f in stats_dir.glob("*.json"):
        rec = json.loads(f.read_text())
        recs[rec["role"]] = rec
    recs["returncode"] = r.returncode
    recs["stderr"] = r.stderr.strip().splitlines()[-3:]
    return recs


def _pair(mission_path, steps: int) -> dict:
    """One run of the bare pymavlink pair (aerotool.benchpair) for `steps` control periods."""
    from aerotool.benchpair import pair

    return pair(mission_path, steps)


def _summarise(recs: dict) -> dict:
    p, o, f = recs.get("plant"), recs.get("offboard"), recs.get("fly")
    if not (p and o and f):
        raise RuntimeError(f"aerotool fly did not report (exit {recs.get('returncode')}): "
                           f"{' | '.join(recs.get('stderr') or [])}")
    pm, fm = p["marks"], f["marks"]
    sim_s = (p["sim_us"]["last_step"] - p["sim_us"]["first_setpoint"]) * 1e-6
    wall_s = pm["last_step"] - pm["first_setpoint"]
    steps = p["counters"]["steps"]
    out = {
        "exit": recs["returncode"],
        "simulated_s": p["sim_us"]["last_step"] * 1e-6,
        "steps": steps,
        "rtf": sim_s / wall_s,
        "us_per_step": wall_s / max(steps - 1, 1) * 1e6,
        "startup_s": pm["first_setpoint"] - fm["launch"],
        "plant_ready_s": pm["ready"] - fm["launch"],
        "offboard_ready_s": o["marks"]["ready"] - fm["launch"],
        "stop_s": fm["plant_done"] - pm["last_step"],
        "merge_s": fm["merged"] - fm["plant_done"],
        "review_s": fm["reviewed"] - fm["merged"],
        "total_s": fm["reviewed"] - fm["launch"],
        "rss_mb": {"plant": p["rss_peak_kb"] / 1024, "offboard": o["rss_peak_kb"] / 1024,
                   "fly": f["rss_peak_kb"] / 1024},
        "log_mb": f.get("log_bytes", 0) / 1e6,
        "accelerated": p.get("accelerated"),
        "cpu_us_per_step": {role: (rec["cpu_at"]["stopped"] - rec["cpu_at"]["first_setpoint"])
                            / steps * 1e6 for role, rec in (("plant", p), ("offboard", o))
                            if "stopped" in rec.get("cpu_at", {})
                            and "first_setpoint" in rec.get("cpu_at", {})},
    }
    if p.get("profile"):
        parts = {}
        for role, rec in (("plant", p), ("offboard", o)):
            parts[role] = {k: v / steps / 1000.0 for k, v in sorted(rec["parts_ns"].items())}
        out["parts_us"] = parts
    return out


def _median(vals):
    v = sorted(vals)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _inprocess(mission) -> dict:
    import time

    from aerotool.inprocess import fly_in_process

    fly_in_process(mission.replace("task", force_duration_s=1.0), keep=False)   # warm
    out = {}
    for keep in (False, True):
        best = None
        for _ in range(3):
            t = time.perf_counter()
            r = fly_in_process(mission, keep=keep)
            dt = time.perf_counter() - t
            best = dt if best is None or dt < best else best
        out["keep" if keep else "no_keep"] = {"rtf": r.t_end_s / best, "wall_s": best,
                                               "simulated_s": r.t_end_s, "outcome": r.outcome}
    return out


def run(args) -> int:
    import json
    import math
    import tempfile
    from pathlib import Path

    from aerotool.errors import UsageError
    from aerotool.mission.model import default_mission_path, load_mission

    if args.rounds < 1:
        raise UsageError(f"--rounds: expected >= 1, got {args.rounds}")
    mission_path = Path(args.mission) if args.mission else default_mission_path()
    mission = load_mission(mission_path)
    res: dict = {"mission": str(mission_path), "targets": TARGETS}
    say = (lambda *a: None) if args.json else (lambda *a: print(*a, file=sys.stderr, flush=True))
    with tempfile.TemporaryDirectory(prefix="aerotool-bench-") as folder:
        say(f"aerotool bench: {mission.meta.name}, {args.rounds} lockstep runs, each followed by"
            f" the bare pymavlink pair ...")
        runs, pairs, ratios = [], [], []
        for k in range(args.rounds):         # fly, pair, fly, pair ...: the same box load
            runs.append(_summarise(_fly(mission_path.resolve(), folder, {}, f"run{k}")))
            if not args.no_pair:
                pairs.append(_pair(mission_path.resolve(), runs[0]["steps"]))
                before = pairs[-2]["rtf"] if k else pairs[-1]["rtf"]
                ratios.append(runs[-1]["rtf"] / math.sqrt(before * pairs[-1]["rtf"]))
        res["fly_runs"] = runs
        if pairs:
            res["pair_runs"] = pairs
            res["pair"] = {"rtf": _median([r["rtf"] for r in pairs]),
                           "us_per_step": _median([r["us_per_step"] for r in pairs]),
                           "steps": pairs[0]["steps"],
                           "parts_us": {role: {n: _median([r["parts_us"][role][n] for r in pairs])
                                               for n in pairs[0]["parts_us"][role]}
                                        for role in ("plant", "offboard")}}
            res["ratio"] = {"median_of_rounds": _median(ratios), "rounds": ratios,
                            "target": TARGETS["ratio"]}
            # the steadier form: CPU per step of both processes, the pair's over fly's, per round
            cpu = [sum(sum(p["parts_us"][role].values()) for role in ("plant", "offboard"))
                   / sum(r["cpu_us_per_step"].values())
                   for p, r in zip(pairs, runs) if r["cpu_us_per_step"]]
            if cpu:
                res["ratio"]["cpu_median_of_rounds"] = _median(cpu)
                res["ratio"]["cpu_rounds"] = cpu
        res["fly"] = {k: _median([r[k] for r in runs]) for k in
                      ("rtf", "us_per_step", "startup_s", "plant_ready_s", "offboard_ready_s",
                       "stop_s", "merge_s", "review_s", "total_s", "log_mb")}
        res["fly"]["cpu_us_per_step"] = {k: _median([r["cpu_us_per_step"].get(k, 0.0)
                                                     for r in runs])
                                         for k in ("plant", "offboard")}
        res["fly"]["rss_mb"] = {k: max(r["rss_mb"][k] for r in runs)
                                for k in ("plant", "offboard", "fly")}
        res["fly"]["simulated_s"] = runs[0]["simulated_s"]
        res["fly"]["exit"] = [r["exit"] for r in runs]
        res["fly"]["accelerated"] = runs[0]["accelerated"]
        if not args.no_profile:
            say("aerotool bench: profile run ...")
            res["profile"] = _summarise(_fly(mission_path.resolve(), folder,
                                             {"AEROTOOL_PROFILE": "1"}, "profile"))
        if not args.no_cold:
            say("aerotool bench: cold numba cache run (compiles the kernels) ...")
            cache = Path(folder) / "numba-cold"
            res["cold"] = _summarise(_fly(mission_path.resolve(), folder,
                                          {"NUMBA_CACHE_DIR": str(cache)}, "cold"))
            res["warm_again"] = _summarise(_fly(mission_path.resolve(), folder,
                                                {"NUMBA_CACHE_DIR": str(cache)}, "warm"))
    if not args.no_inprocess:
        say("aerotool bench: in-process core ...")
        res["inprocess"] = _inprocess(mission)
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        print(format_report(res))
    return 0


def format_report(res: dict) -> str:
    f = res["fly"]
    t = res["targets"]
    ok = lambda good: "ok" if good else "MISSED"
    lines = [f"aerotool bench: {res['mission']} ({f['simulated_s']:.1f} s simulated, "
             f"{len(res['fly_runs'])} runs, compiled kernels: {f['accelerated']})", ""]
    lines.append("aerotool fly, lockstep, full log (median):")
    lines.append(f"  real-time factor      {f['rtf']:7.1f}x   target >= {t['fly_rtf']:g}  "
                 f"{ok(f['rtf'] >= t['fly_rtf'])}   ({f['us_per_step']:.0f} us wall per 4 ms step;"
                 f" runs: {', '.join(format(r['rtf'], '.1f') for r in res['fly_runs'])})")
    lines.append(f"  start-up to 1st setpoint {f['startup_s']:5.2f} s  target <= "
                 f"{t['startup_s']:g} s  {ok(f['startup_s'] <= t['startup_s'])}   (plant ready "
                 f"{f['plant_ready_s']:.2f} s, offboard ready {f['offboard_ready_s']:.2f} s)")
    if "pair" in res:
        pa, ra = res["pair"], res["ratio"]
        lines.append(f"  bare pymavlink pair   {pa['rtf']:7.1f}x   (the floor, one run after each fly "
                     f"run: {pa['us_per_step']:.0f} us wall per step; runs: "
                     f"{', '.join(format(r['rtf'], '.1f') for r in res['pair_runs'])})")
        lines.append(f"  fly / pair            {ra['median_of_rounds']:7.2f}x   target >= "
                     f"{ra['target']:g}  {ok(ra['median_of_rounds'] >= ra['target'])}   (median "
                     f"of the rounds, each over the pair runs either side: "
                     f"{', '.join(format(r, '.2f') for r in ra['rounds'])})")
        if "cpu_median_of_rounds" in ra:
            pcpu = sum(sum(v.values()) for v in pa["parts_us"].values())
            lines.append(f"  CPU pair / fly        {ra['cpu_median_of_rounds']:7.2f}x   (the steadier "
                         f"form: CPU us per step of both processes, pair {pcpu:.0f} over fly's, "
                         f"per round: {', '.join(format(r, '.2f') for r in ra['cpu_rounds'])})")
        if "profile" not in res:                 # else in the per-part table below
            for role, parts in pa["parts_us"].items():
                lines.append(f"  pair {role:9} CPU us " + ", ".join(
                    f"{n} {v:.1f}" for n, v in parts.items()))
    cpu = f.get("cpu_us_per_step", {})
    if cpu:
        lines.append(f"  CPU per step          plant {cpu.get('plant', 0):.0f} us + offboard "
                     f"{cpu.get('offboard', 0):.0f} us = {sum(cpu.values()):.0f} us (process "
                     f"CPU time over the loop; the rest of the wall time is switching)")
    rss = f["rss_mb"]
    worst = max(rss["plant"], rss["offboard"])
    lines.append(f"  peak RSS              plant {rss['plant']:.0f} MB, offboard "
                 f"{rss['offboard']:.0f} MB, fly {rss['fly']:.0f} MB   target <= "
                 f"{t['rss_mb']:g} MB  {ok(worst <= t['rss_mb'])}")
    lines.append(f"  after the loop        stop {f['stop_s']:.2f} s, merge {f['merge_s']:.2f} s, "
                 f"review {f['review_s']:.2f} s (not in the RTF); whole command "
                 f"{f['total_s']:.2f} s; log {f['log_mb']:.1f} MB")
    if "cold" in res:
        c, w = res["cold"], res["warm_again"]
        lines.append(f"  numba cache           cold start-up {c['startup_s']:.2f} s (compiles "
                     f"once per clone), warm {w['startup_s']:.2f} s")
    if "profile" in res and "parts_us" in res["profile"]:
        pr = res["profile"]
        lines.append("")
        lines.append(f"CPU per control period, us (profile run: RTF {pr['rtf']:.1f} with the "
                     f"probes):")
        names = ("core", "encode", "decode", "socket", "log", "other")
        lines.append("  " + f"{'':14}" + "".join(f"{n:>9}" for n in names) + f"{'total':>9}")
        for role, parts in pr["parts_us"].items():
            lines.append("  " + f"{role:14}" + "".join(f"{parts.get(n, 0.0):9.1f}" for n in names)
                         + f"{sum(parts.values()):9.1f}")
        lines.append("  (plant core = PlantCore.step + setpoint + telemetry; controller core = "
                     "Sample + OffboardCore.step)")
        if "pair" in res:
            for role, parts in res["pair"]["parts_us"].items():
                lines.append("  " + f"{'pair ' + role:14}" + "".join(
                    f"{parts.get(n, 0.0):9.1f}" if n in parts else f"{'-':>9}" for n in names)
                    + f"{sum(parts.values()):9.1f}")
            lines.append("  (the pair: core = the period kernel / a trivial compiled controller; "
                         "pymavlink encode and parse_buffer; no log; median of its runs, no "
                         "probes but its own laps)")
        lines.append("  PERFORMANCE.md: " + "; ".join(f"{k} {v}" for k, v in
                                                      PARTS_REF_US.items()))
    if "inprocess" in res:
        ip = res["inprocess"]
        a, b = ip["no_keep"], ip["keep"]
        lines.append("")
        lines.append(f"in-process core (plant core + offboard core, no sockets, no log):")
        lines.append(f"  real-time factor      {a['rtf']:7.1f}x   target >= {t['inprocess_rtf']:g}"
                     f"  {ok(a['rtf'] >= t['inprocess_rtf'])}   ({a['wall_s']:.3f} s for "
                     f"{a['simulated_s']:.1f} s, {a['outcome']})")
        lines.append(f"  with records kept     {b['rtf']:7.1f}x   (truth + status per step)")
    lines.append("")
    lines.append("PERFORMANCE.md reference figures (this kind of 2-core machine):")
    for k, v in REFERENCE.items():
        lines.append(f"  {k:58} {v}")
    return "\n".join(lines)
