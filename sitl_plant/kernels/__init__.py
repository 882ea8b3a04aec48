"""The plant's per-step arithmetic, written once, split by law.

Numba-compilable functions (`mission.jit.njit`; interpreted with AEROTOOL_NUMBA=0, bit for bit
the same) on the records declared in `state` (one-row tables); `physics.Physics`, `sensors.Sensors` and the
autopilot's rate loop are named views over them and `core.PlantCore` runs `tick.period` on them.
The rooms:
- `state`: the records' declarations, the event and mode codes, the named constants;
- `rng`: Python's Mersenne Twister and its normals (the sensors' noise streams);
- `contact`: the tool and the body against the work surface and the ground; the substep bounds;
- `rigid_body`: actuators (clamp, motor lag), RK4 with substeps, the derived flags and events;
- `sensing`: IMU, force/torque sensor (delay ring), state estimate;
- `rate_loop`: the paper's rate loop and the PID (PX4's is sitl_plant.px4);
- `tick`: one control period in order (`period`), the /truth record.
This package re-exports their public names (`from sitl_plant import kernels as K`; K.period,
K.BODY, ...). DEVNOTES "sitl_plant/" (`kernels/`); the model: DEVNOTES "The physics model",
THEORY 0-1. Frames: world NED, body FRD, quaternion wxyz body -> NED; SI units, times in us.
"""

from __future__ import annotations

from aerotool.mission import airframe as AF
from aerotool.mission.jit import stamp_dependencies

from .. import px4 as X4
from . import contact, rate_loop, rigid_body, rng, sensing, state, tick
from .contact import surface_h_n, wrench, wrench6
from .rate_loop import paper_torque, pid_torque, rate_torque, rate_torque_of
from .rigid_body import derive, derive_at, physics_step, step
from .rng import mt_random, normal3
from .sensing import estimate, imu, sense_estimate, sense_imu, sense_wrench, wrench_sensor
from .state import *  # noqa: F403  (the records, codes and constants)
from .tick import (pack_truth, period, switch_setpoint, truth_dict, truth_into, truth_of,
                   truth_record, truth_table)

__all__ = ["period", "physics_step", "derive", "imu", "wrench_sensor", "estimate",
           "rate_torque", "mt_random", "normal3", "CHANNELS"]

SOURCES = (X4, AF, state, rng, contact, rigid_body, sensing, rate_loop, tick)
"""The modules compiled into these kernels (the rooms, sitl_plant.px4 and what it compiles in):
each kernel's on-disk cache depends on their source too (mission.jit.stamp_dependencies)."""
for _fn in (period, physics_step, step, derive, derive_at, rate_torque, rate_torque_of, imu,
            wrench_sensor, estimate, pack_truth, truth_into, switch_setpoint):
    stamp_dependencies(_fn, SOURCES)
