"""One sweep run, in whatever process runs it (a local worker or a Dask worker): `run_task`.

`run_task(task) -> row` never raises for the run's own sake (an error row with a one-line
reason); in process with metrics while it flies, or `aerotool fly` with `wire`. The task's keys
and the cooperative time limit: docs/DEVNOTES.md "Sweeps".
"""

from __future__ import annotations

import math
import time

from aerotool.sweep.metrics import METRIC_NAMES, RunMetrics

ROW_RESULT_KEYS = ("outcome", "reason", *METRIC_NAMES, "wall_s", "cpu_s")


class RunTimeLimit(Exception):
    """The run went past its wall-clock limit."""


class _Metrics(RunMetrics):
    """RunMetrics with the cooperative wall-clock limit."""

    def __init__(self, kind, radius_m, deadline):
        super().__init__(kind, radius_m)
        self.deadline = deadline

    def rows(self, rows, phase):
        if time.monotonic() > self.deadline:
            raise RunTimeLimit
        super().rows(rows, phase)

    def step(self, truth, status):
        if time.monotonic() > self.deadline:
            raise RunTimeLimit
        super().step(truth, status)


def error_row(task: dict, reason: str, wall_s: float | None = None) -> dict:
    row = {"run_id": task["run_id"], **dict.fromkeys(ROW_RESULT_KEYS)}
    row.update(outcome="error", reason=_one_line(reason), wall_s=wall_s)
    return row


def _one_line(text: str) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= 500 else text[:497] + "..."


def _outcome(text: str | None) -> tuple[str, str]:
    if text == "completed":
        return "completed", ""
    text = text or "no outcome"
    return ("aborted" if text.startswith("aborted") else "error"), text


def _cpu_s() -> float:
    """CPU time of this process and its waited-for children (the wire's two processes), s."""
    import resource

    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + c.ru_utime + c.ru_stime


def run_task(task: dict) -> dict:
    """Fly one task; the row (run_id, outcome, reason, the metrics, t_end_s, wall_s, cpu_s:
    the CPU time the run took, which a loaded machine does not inflate as it does wall_s)."""
    t0 = time.monotonic()
    c0 = _cpu_s()
    limit = float(task.get("time_limit_s") or math.inf)
    try:
        if task.get("mode") == "wire":
            row = _run_wire(task, limit)
        else:
            row = _run_inprocess(task, t0 + limit)
    except RunTimeLimit:
        return error_row(task, f"time limit of {limit:g} s (wall clock) reached",
                         time.monotonic() - t0)
    except Exception as e:  # noqa: BLE001 - a run's failure is a row, never a lost sweep
        return error_row(task, f"{type(e).__name__}: {e}", time.monotonic() - t0)
    row["run_id"] = task["run_id"]
    row["wall_s"] = time.monotonic() - t0
    row["cpu_s"] = _cpu_s() - c0
    return row


def _run_inprocess(task: dict, deadline: float) -> dict:
    from aerotool.inprocess import fly_in_process
    from aerotool.mission.model import parse_mission

    m = parse_mission(task["mission_text"], task.get("source", "<sweep>"))
    acc = _Metrics(m.surface.kind, m.surface.radius_m, deadline)
    log_path = task.get("log_path")
    if log_path:
        from aerotool.runlog.log import LogWriter
        from aerotool.runlog.writer import run_metadata

        with LogWriter(log_path, metadata=run_metadata(m.meta.name, task["seed"], "inprocess",
                                                       run_id=task["run_id"]),
                       attachments={"mission.toml": task["mission_text"]}) as w:
            res = fly_in_process(m, seed=task["seed"], keep=False, metrics=acc, recorder=w)
    else:
        res = fly_in_process(m, seed=task["seed"], keep=False, metrics=acc)
    outcome, reason = _outcome(res.outcome)
    return {"outcome": outcome, "reason": reason, **acc.result(res.stats)}


def _run_wire(task: dict, limit_s: float) -> dict:
    """`aerotool fly` on the task's mission (its own file), metrics from its log."""
    import os
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    keep = task.get("log_path")
    with tempfile.TemporaryDirectory(prefix="aerotool-sweep-") as tmp:
        mission_file = Path(tmp) / "mission.toml"
        mission_file.write_text(task["mission_text"], encoding="utf-8")
        log = Path(keep) if keep else Path(tmp) / "run.mcap"
        cmd = [sys.executable, "-m", "aerotool.cli", "fly", str(mission_file), "--seed",
               str(task["seed"]), "--log", str(log), "--quiet"]
        if task.get("instance") is not None:
            cmd += ["--instance", str(task["instance"])]
        if math.isfinite(limit_s):
            cmd += ["--timeout", repr(limit_s)]
        try:
            p = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               timeout=limit_s + 30 if math.isfinite(limit_s) else None,
                               env=dict(os.environ), text=True)
        except subprocess.TimeoutExpired:
            raise RunTimeLimit from None
        if p.returncode not in (0, 1) or not log.is_file():
            tail = (p.stderr or "").strip().splitlines()
            raise RuntimeError(f"aerotool fly exited {p.returncode}"
                               + (f": {tail[-1]}" if tail else ""))
        return metrics_from_log(log)


def metrics_from_log(path) -> dict:
    """The row's result columns of a run log (review's summary; the wire mode's metrics)."""
    import numpy as np

    from aerotool.review.metrics import load_run, summarize

    d = load_run(path)
    s = summarize(d)
    row = dict.fromkeys(ROW_RESULT_KEYS)
    row["outcome"], row["reason"] = _outcome("completed" if s["completed"] else s["outcome"])
    f, tg, att = s["force"] or {}, s["tangential"] or {}, s["attitude"]
    row["force_rms_pct"] = f.get("rms_error_pct")
    row["true_force_rms_pct"] = f.get("truth_rms_error_pct")
    row["tangential_rms_mm"] = (tg["rms_error_m"] * 1e3 if tg.get("rms_error_m") is not None
                                else None)
    row["max_tilt_deg"] = att["max_tilt_deg"]
    row["max_rate_rad_s"] = att["max_rate_rad_s"]
    nu = d.status["nu"]
    if len(nu):
        n = np.linalg.norm(nu, axis=1)
        n = n[np.isfinite(n)]
        row["max_nu_rad_s"] = float(n.max()) if n.size else None
    c = d.counters.get("/plant/counters") or {}
    steps = None                     # the plant's physics steps: its rate times its time
    if d.mission is not None and s["end_s"]:
        steps = d.mission.plant.physics_rate_hz * s["end_s"]
    if steps and any(k.startswith("saturated_steps_") for k in c):
        for a in ("roll", "pitch", "yaw", "thrust"):
            row[f"sat_{a}_share"] = c.get(f"saturated_steps_{a}", 0) / steps
    row["t_end_s"] = s["end_s"]
    return row
