"""`aerotool review LOG [--plots DIR] [--json] [--repair OUT]`: a run's MCAP log summarised.

Like PX4 Flight Review: /truth, /offboard/status, /events (docs/LOG.md) and `mission.toml` in; a
summary (--json: one object), PNGs with --plots, a repaired copy first with --repair; exit 0
whatever the verdict, 2 for a missing or unreadable log; a log cut short is reviewed up to its end.
This module is the command (`load_summary`, `format_summary` serve `aerotool fly`); `metrics`,
`text`, `plots` do the work. Every number and JSON key: docs/DEVNOTES.md "What review's numbers mean".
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
    """The summary of a log file (raises runlog.log.LogError for a missing / non-MCAP file)."""
    return summarize(load_run(path))


def run(args) -> int:
    from aerotool.runlog.log import LogError, repair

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

