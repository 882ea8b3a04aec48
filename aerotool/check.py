"""`aerotool check [MISSION]`: validate a mission file and print every resolved value."""

from __future__ import annotations

import dataclasses
import sys

from aerotool.mission.model import default_mission_path, load_mission


def add_arguments(p) -> None:
    p.add_argument("mission", nargs="?", help="mission TOML file (default: mission/wall.toml)")


def run(args) -> int:
    m = load_mission(args.mission or default_mission_path())
    from aerotool.mission.feasibility import require_feasible, warning_lines
    warnings = warning_lines(require_feasible(m), m.path)    # impossible: one line, exit 2
    for f in dataclasses.fields(m):
        if f.name in ("text", "path", "derived"):
            continue
        section = getattr(m, f.name)
        name = 'mission' if f.name == 'meta' else f.name
        print(f"[{name}]")
        for sf in dataclasses.fields(section):
            note = " (not set in the file: derived)" if f"{name}.{sf.name}" in m.derived else ""
            print(f"{sf.name} = {_toml(getattr(section, sf.name))}   # {sf.metadata['doc']}{note}")
        print()
    for line in warnings:
        print(f"aerotool check: {line}", file=sys.stderr)
    n_w = sum(1 for line in warnings if ": warning: " in line)
    n_n = len(warnings) - n_w
    parts = ([f"{n_w} warning{'s' if n_w > 1 else ''}"] if n_w else []) + \
        ([f"{n_n} note{'s' if n_n > 1 else ''}"] if n_n else [])
    print(f"{m.path}: ok" + (f" ({', '.join(parts)})" if parts else ""))
    return 0


def _toml(v) -> str:
    """A value as TOML writes it (the printed lines can be pasted into a mission file)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)
