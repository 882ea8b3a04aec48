"""The run log's public face (docs/LOG.md): the names callers import, from the modules that do the work.

- `runlog.writer`: `LogWriter` (one process's MCAP file), `encode`, `event_message`,
  `run_metadata`, `git_commit`, `aerotool_version`, `open_log_file`, `LogError`.
- `runlog.reader`: `read_log` / `LogReader` / `LogMessage` (files cut short read up to their
  last complete chunk), `merge` (the parts of a run into one file) and `repair`.
- `runlog.scene`: the Foxglove 3D messages; merge derives /tf and /scene with its SceneDeriver.
"""

from __future__ import annotations

from .reader import LogMessage, LogReader, merge, read_log, repair
from .writer import (LogError, LogWriter, aerotool_version, encode, event_message, git_commit,
                     open_log_file, run_metadata)

__all__ = [
    "LogWriter", "LogReader", "LogMessage", "LogError", "read_log", "merge", "repair",
    "run_metadata", "git_commit", "aerotool_version", "encode", "open_log_file", "event_message",
]
