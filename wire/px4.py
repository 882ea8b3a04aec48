"""PX4's wire conventions that both sides share (docs/WIRE.md): identities, custom modes, ports.

custom_mode = main << 16 | sub << 24 (px4_custom_mode.h). DO_SET_MODE carries the main and sub
mode as small integers in param2 / param3, never the packed word.
"""

from __future__ import annotations

# identities
PLANT_SYSID, PLANT_COMPID = 1, 1            # AUTOPILOT1 (of instance 0: see sitl_sysid)
OFFBOARD_SYSID, OFFBOARD_COMPID = 1, 191    # ONBOARD_COMPUTER
FT_SENSOR_SYSID, FT_SENSOR_COMPID = 1, 158  # the F/T sensor driver on the companion computer:
#                                             MAV_COMP_ID_PERIPHERAL (generic peripheral)
FT_SENSOR_MAV_TYPE = 0                      # MAV_TYPE_GENERIC (MAVLink has no force-sensor type)

# PX4 SITL's simulator link (px4-rc.mavlinksim: `simulator_mavlink start -c $((4560 +
# px4_instance))`): PX4 is the TCP client, the simulator (the plant with --autopilot px4) listens
SIMULATOR_TCP_PORT = 4560


def px4_sitl_sysid(instance: int) -> int:
    """MAV_SYS_ID of PX4 SITL instance N: N + 1 (init.d-posix/rcS: `param set MAV_SYS_ID
    $((px4_instance+1))`)."""
    return instance + 1


# ports of PX4 SITL instance 0; instance N adds N to each
PLANT_API_PORT = 14580        # plant binds
CLIENT_API_PORT = 14540       # plant sends to, offboard / MAVSDK listen
PLANT_GCS_PORT = 18570        # plant binds
GCS_PORT = 14550              # plant sends to, QGroundControl listens
# The F/T sensor device (ours, not PX4's: on a real vehicle the sensor is wired to the companion
# computer): the API link's pair + 1000, beside PX4 SITL's 14580/14540, 18570/14550,
# 14280/14030 (camera) and 13030/13280 (gimbal); instance N adds N like the others.
FT_SENSOR_PORT = 15580        # the sensor device binds (it receives nothing it needs)
FT_CLIENT_PORT = 15540        # the sensor device sends to, the offboard listens

# (main, sub) per mode name
MODES = {
    "POSCTL": (3, 0),
    "TAKEOFF": (4, 2),
    "HOLD": (4, 3),
    "LAND": (4, 6),
    "MISSION": (4, 4),
    "RTL": (4, 5),
    "OFFBOARD": (6, 0),
}

BASE_MODE_CUSTOM_MODE_ENABLED = 1
BASE_MODE_SAFETY_ARMED = 128
# MAV_MODE_FLAG bits PX4 sets besides custom/armed (stabilize | guided | auto)
BASE_MODE_STABILIZE_ENABLED = 16
BASE_MODE_GUIDED_ENABLED = 8
BASE_MODE_AUTO_ENABLED = 4

MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5


def custom_mode(name: str) -> int:
    """The packed 32-bit custom_mode of a mode name."""
    main, sub = MODES[name]
    return (main << 16) | (sub << 24)


def mode_name(custom: int) -> str | None:
    """The mode name of a packed custom_mode, or None when unknown."""
    main, sub = (custom >> 16) & 0xFF, (custom >> 24) & 0xFF
    for name, (m, s) in MODES.items():
        if m == main and (s == sub or (m != 4 and sub == 0)):
            return name
    return None


def mode_of_set_mode(param2: float, param3: float) -> str | None:
    """The mode requested by DO_SET_MODE's param2 (main) / param3 (sub), or None."""
    try:
        main, sub = int(param2), int(param3)
    except (ValueError, OverflowError):
        return None
    for name, (m, s) in MODES.items():
        if m == main and (s == sub or m != 4):
            return name
    return None


PORT_BASES = (PLANT_API_PORT, CLIENT_API_PORT, PLANT_GCS_PORT, GCS_PORT, FT_SENSOR_PORT,
              FT_CLIENT_PORT)


MAX_INSTANCE = 65535 - max(PORT_BASES)
"""The largest SITL instance offset whose every port (base + N) is a UDP port (<= 65535)."""


def instance_error(instance: int) -> str | None:
    """A one-line complaint about an --instance value, or None when its ports all exist."""
    if not 0 <= instance <= MAX_INSTANCE:
        return (f"--instance: expected 0..{MAX_INSTANCE} (every port base + N must be <= 65535; "
                f"the highest base is {max(PORT_BASES)}), got {instance}")
    return None


def ports_free(instance: int) -> bool:
    """Whether the six UDP ports of a SITL instance can be bound now (the client API port on
    0.0.0.0, and the F/T client port on 0.0.0.0, as the offboard and MAVSDK bind them; the others on loopback)."""
    import socket

    socks = []
    try:
        for base in PORT_BASES:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind(("0.0.0.0" if base in (CLIENT_API_PORT, FT_CLIENT_PORT) else "127.0.0.1",
                    base + instance))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


EXIT_PORTS_BUSY = 75
"""Exit code of `aerotool plant` / `offboard` when their UDP ports are taken (EX_TEMPFAIL): the
mission is fine, another instance is not; `aerotool fly` then relaunches on another instance."""


def free_instance(start: int, stop: int, step: int = 1) -> int:
    """The first instance in range(start, stop, step) whose ports are free (tests, benchmarks)."""
    for n in range(start, stop, step):
        if ports_free(n):
            return n
    raise RuntimeError(f"no free SITL instance ports in {start}..{stop}")


def sitl_sysid(instance: int) -> int:
    """PX4 SITL's MAV_SYS_ID of instance N: N + 1 (rcS); MAVLink ids are 1..255, so instances
    from 255 on wrap round (N mod 255 + 1)."""
    return int(instance) % 255 + 1
