"""`aerotool review LOG [--plots DIR] [--json] [--repair OUT]`: a run's MCAP log summarised.

Like PX4 Flight Review: reads /truth, /offboard/status and /events (LOG.md) and the run's
attachment `mission.toml`; prints a summary (with --json the same as one JSON object); with
--plots writes PNGs (tip.png, force.png, nu_phase.png, attitude.png, thrust.png); with --repair
first writes a clean copy of a log that was cut short and reviews that. Exit 0 whatever the
verdict; a missing or unreadable log is one line and exit 2. A log cut short (killed writer,
truncated bytes, a merged part cut short, a repaired copy) is reviewed up to where it ends and
the summary says so. `load_summary(path)` / `format_summary(summary)` serve `aerotool fly`.

Modules: `metrics` (the log read into arrays and reduced to the summary dict: numbers only),
`text` (the summary as lines or JSON), `plots` (matplotlib, only there); this one is the command.

Definitions
- Force phase: the /offboard/status samples whose `phase` is "force"; it ends where the next
  phase starts. f_d's final value is its maximum over the force phase; the *steady window* is the
  force-phase samples where f_d has reached it (f_d >= final * (1 - 1e-6)).
- Force error: f_h - f_d with f_h = `force_normal_n` (the sensor, as the controller saw it) over
  the steady window; `truth_rms_error_n` (and `truth_rms_error_pct`, of f_d) is the same with the
  true normal force n . f_e (/truth) over the steady window's time span (after the ramp). The
  verdict's force bar judges the controller: the true force (`judged` = "truth"), or the sensor
  when /truth has none (`judged` = "sensor"). The sensor's own noise ([sensors] force_noise_n,
  `sensor_noise_n`) is shown beside it: at f_d = 2 N, 0.05 N of noise alone is 2.5 % of f_d.
- Tangential error |q_l - q_d| over the force phase, in metres: plane (m, m) as is; sphere
  (polar, azimuth rad) -> (r dvt, r sin vt dvp); cylinder (azimuth rad, m) -> (r dvp, dz).
- Time in contact: sum of the /truth sample intervals that start in contact. Contact losses:
  in_contact falling edges after the first touch and before the force phase ends (the retreat's
  deliberate lift-off is not a loss).
- Tilt: angle between body z and world down, from the quaternion; |omega| from /truth.
- Failsafes: events whose name starts with "failsafe" or is offboard_loss, abort, escape,
  collision or hard_landing. Outcome: the text of the last event named "outcome" or
  "mission_end" (completed when it starts with completed / complete / success / succeeded /
  done / ok / pass, e.g. "completed" vs "aborted: <reason>"); without one, from the last phase
  (completed only if it is "done" or the mission's final phase, the log is complete and no
  failsafe fired).
- Verdict PASS when completed, no failsafe, and the (true) force RMS error <= 2 % of f_d and
  tangential RMS <= 5 mm; otherwise FAIL with the reasons.

JSON keys (times in s of simulated time; null when not available)
  log, log_complete (bool), cut_short (why the data ends early, or null),
  run {mission, seed, mode, aerotool_version, git_commit}, mission_parsed (bool), surface_kind,
  duration_s, start_s, end_s, samples {truth, status, events},
  phases [{phase, start_s, end_s, duration_s}],
  contact {first_touch_s, time_in_contact_s, contact_losses, switches_to_force,
           switches_to_approach},
  force {desired_n, steady_start_s, steady_end_s, samples, mean_n, rms_error_n, rms_error_pct,
         max_abs_error_n, truth_rms_error_n, truth_rms_error_pct, sensor_noise_n,
         judged ("truth" | "sensor" | null)} | null,
  tangential {rms_error_m, max_error_m, samples} | null,
  attitude {max_tilt_deg, max_tilt_t_s, max_rate_rad_s, max_rate_t_s},
  thrust {min_n, max_n, mean_n} | null,
  events [{t_s, level, name, text, source}], failsafes [same],
  outcome (str, e.g. "completed" or "aborted: <reason>"), completed (bool),
  outcome_source ("event" | "last_phase"),
  verdict ("PASS" | "FAIL"), reasons [str], thresholds {force_rms_pct, tangential_rms_m},
  link (null on a perfect link) {up, down: {sent, lost, lost_pct, duplicated, reordered,
  delivered}, compensated_ms: the latency the offboard predicted over},
  saturation (null when the log says nothing about it) {counters: the plant's non-zero counters
  whose name contains "saturat", events: {saturation | torque_saturated | thrust_saturated:
  count}, first_event_s, first_text, force_phase_pct: {roll, pitch, yaw, thrust: % of the force
  phase's physics steps at the limit, from /truth saturated_steps} | null},
  plots [paths] (only with --plots).
"""

from __future__ import annotations

import os
import sys

from aerotool.errors import UsageError

from .metrics import (COMPLETED_WORDS, FAILSAFE_NAMES, FORCE_RMS_PCT_MAX, LEVEL_NAMES,
                      OUTCOME_NAMES, TANGENTIAL_RMS_M_MAX, TOPICS, RunData, euler_zyx_deg,
                      load_run, phases_of, summarize, tangential_error_m, tilt_deg)
from .text import format_summary, to_json

__all__ = [
    "add_arguments", "run", "load_summary", "load_run", "summarize", "format_summary", "to_json",
    "write_plots", "RunData", "phases_of", "euler_zyx_deg", "tilt_deg", "tangential_error_m",
    "FORCE_RMS_PCT_MAX", "TANGENTIAL_RMS_M_MAX", "FAILSAFE_NAMES", "OUTCOME_NAMES",
    "COMPLETED_WORDS", "LEVEL_NAMES", "TOPICS",
]


def write_plots(d: RunData, out_dir, summary: dict | None = None) -> list[str]:
    """aerotool.review.plots.write_plots (matplotlib is imported only here, on use)."""
    from .plots import write_plots as _write_plots

    return _write_plots(d, out_dir, summary)


def add_arguments(p) -> None:
    p.add_argument("log", help="the run's MCAP log (logs/<mission>-<time>.mcap)")
    p.add_argument("--plots", metavar="DIR", help="write PNG plots into DIR (created if needed)")
    p.add_argument("--json", action="store_true",
                   help="print the summary as one JSON object (keys: see the module doc)")
    p.add_argument("--repair", metavar="OUT",
                   help="first write a clean, complete copy of LOG (e.g. a run that was killed) "
                        "to OUT, then review that copy")


def load_summary(path) -> dict:
    """The summary of a log file (raises wirelog.log.LogError for a missing / non-MCAP file)."""
    return summarize(load_run(path))


def run(args) -> int:
    from wirelog.log import LogError, repair

    path = args.log
    try:
        if getattr(args, "repair", None):
            res = repair(args.log, args.repair)
            print(f"aerotool review: {args.log}: {res['status'][os.path.basename(args.log)]}; "
                  f"{res['messages']} messages written to {args.repair}", file=sys.stderr)
            path = args.repair
        data = load_run(path)
    except LogError as e:
        raise UsageError(str(e)) from None
    summary = summarize(data)
    if args.plots:
        try:
            os.makedirs(args.plots, exist_ok=True)
        except OSError as e:
            raise UsageError(f"{args.plots}: cannot create the plot folder: "
                             f"{e.strerror or e}") from None
        summary["plots"] = write_plots(data, args.plots, summary)
    if args.json:
        print(to_json(summary))
    else:
        print(format_summary(summary))
    return 0

