"""`aerotool check [MISSION]`: validate a mission file and print every resolved value."""

from __future__ import annotations

import dataclasses

from mission.model import default_mission_path, load_mission


def add_arguments(p) -> None:
    p.add_argument("mission", nargs="?", help="mission TOML file (default: mission/wall.toml)")


def run(args) -> int:
    m = load_mission(args.mission or default_mission_path())
    for f in dataclasses.fields(m):
        if f.name in ("text", "path"):
            continue
        section = getattr(m, f.name)
        print(f"[{'mission' if f.name == 'meta' else f.name}]")
        for sf in dataclasses.fields(section):
            v = getattr(section, sf.name)
            print(f"{sf.name} = {list(v) if isinstance(v, tuple) else v!r}"
                  f"   # {sf.metadata['doc']}")
        print()
    print(f"{m.path}: ok")
    return 0
