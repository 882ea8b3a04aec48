"""MAVLink 2 signing keys shared by plant and offboard (docs/WIRE.md "Security")."""

from __future__ import annotations

from pathlib import Path

from aerotool.mission.model import MissionError


def load_key(path: str | None, mission) -> bytes | None:
    """The 32-byte key from `path`, else from the mission's [link] signing_key_file, else None.

    A relative mission path is taken relative to the mission file. A missing or wrong-sized file is
    a one-line MissionError naming it.
    """
    if not path:
        rel = mission.link.signing_key_file
        if not rel:
            return None
        base = Path(mission.path).parent if mission.path else Path(".")
        p = Path(rel) if Path(rel).is_absolute() else base / rel
        where = f"{mission.path}: [link] signing_key_file"
    else:
        p = Path(path)
        where = "--signing-key"
    try:
        key = p.read_bytes()
    except OSError as e:
        raise MissionError(f"{where}: cannot read {p}: {e.strerror}") from None
    if len(key) != 32:
        raise MissionError(f"{where}: expected a 32-byte key file, got {len(key)} bytes in {p}")
    return key
