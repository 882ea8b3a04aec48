"""PX4's control allocation for a quad X, as a pure formula the feasibility pass can ask: which
torque and thrust do the rotors give for a demanded wrench, under MC_AIRMODE? (issue 22)

PX4 source (main, 2026-03): src/lib/control_allocation/control_allocation/
ControlAllocationSequentialDesaturation.cpp (allocate, mixAirmodeDisabled / RP / RPY, mixYaw,
desaturateActuators, computeDesaturationGain), the mix of ActuatorEffectivenessRotors
(mission.airframe.allocation_matrices). The plant's replica of the same code is the numba kernel
sitl_plant/px4.py `allocate` (mission/ may not import sitl_plant/); tests/mission/test_allocation.py holds
the two equal. Plain Python floats, no I/O; body FRD, normalised torque and thrust (PX4's units),
motor thrust fractions u in [0, 1] (rotor thrust = u max_thrust_n / 4 with THR_MDL_FAC matched
to the motors: [vehicle] motor_thrust_curve).
"""

from __future__ import annotations

from typing import NamedTuple

from . import airframe as AF

__all__ = ["MINIMUM_YAW_MARGIN", "WEAK_EFFECTIVENESS", "Allocation", "allocate", "mixer",
           "allocate_wrench"]

MINIMUM_YAW_MARGIN = 0.15
"""ControlAllocationSequentialDesaturation::mixYaw: the motors' upper bound raised by 15 % while
yaw is desaturated (some yaw response at full thrust), then thrust is cut back to 1."""
WEAK_EFFECTIVENESS = 0.2
"""computeDesaturationGain skips actuators whose desaturation-vector entry is below this."""


def _gain(u, v, umin, umax):
    """computeDesaturationGain: k_min + k_max over the actuators outside [umin, umax]."""
    k_min = k_max = 0.0
    for ui, vi in zip(u, v):
        if abs(vi) < WEAK_EFFECTIVENESS:
            continue
        if ui < umin:
            k = (umin - ui) / vi
            k_min, k_max = min(k_min, k), max(k_max, k)
        if ui > umax:
            k = (umax - ui) / vi
            k_min, k_max = min(k_min, k), max(k_max, k)
    return k_min + k_max


def _desaturate(u, v, umin=0.0, umax=1.0, increase_only=False):
    """desaturateActuators: u + g v, then half of the remaining gain (in place)."""
    g = _gain(u, v, umin, umax)
    if increase_only and g < 0.0:
        return
    for i in range(len(u)):
        u[i] += g * v[i]
    g = 0.5 * _gain(u, v, umin, umax)
    for i in range(len(u)):
        u[i] += g * v[i]


class Allocation(NamedTuple):
    """What the allocator made of a demand: u the motor thrust fractions (clipped to [0, 1]),
    achieved the normalised (roll, pitch, yaw, thrust) they give, demanded what was asked."""
    u: tuple
    achieved: tuple
    demanded: tuple

    def shortfall(self, axis: int) -> float:
        """|demanded - achieved| on one axis (normalised units)."""
        return abs(self.demanded[axis] - self.achieved[axis])


def allocate(mix, eff_n, roll, pitch, yaw, thrust, airmode: int = 0) -> Allocation:
    """ControlAllocationSequentialDesaturation::allocate for the normalised torque (roll, pitch,
    yaw) and collective thrust (up, >= 0). mix[motor][axis] and eff_n[axis][motor]: PX4's
    normalised mix and effectiveness (mission.airframe.allocation_matrices, axes ROLL, PITCH,
    YAW, THRUST). MC_AIRMODE 0: thrust only reduced, roll and pitch desaturated, yaw mixed last
    with the 15 % margin and given up first; 1: thrust may rise for roll/pitch; 2: also for yaw."""
    n = len(mix)
    vr = [mix[i][AF.ROLL] for i in range(n)]
    vp = [mix[i][AF.PITCH] for i in range(n)]
    vy = [mix[i][AF.YAW] for i in range(n)]
    vt = [-mix[i][AF.THRUST] for i in range(n)]       # PX4's THRUST_Z column (z down)
    u = [vr[i] * roll + vp[i] * pitch - vt[i] * thrust for i in range(n)]
    if airmode == 2:
        for i in range(n):
            u[i] += vy[i] * yaw
        _desaturate(u, vt)
        _desaturate(u, vy)
    else:
        if airmode == 1:
            _desaturate(u, vt)
        else:
            _desaturate(u, vt, increase_only=True)       # only reduce thrust
            _desaturate(u, vr)
            _desaturate(u, vp)
        for i in range(n):                               # mixYaw
            u[i] += vy[i] * yaw
        _desaturate(u, vy, 0.0, 1.0 + MINIMUM_YAW_MARGIN)
        _desaturate(u, vt, increase_only=True)
    u = [min(max(x, 0.0), 1.0) for x in u]              # clipActuatorSetpoint
    ach = tuple(sum(eff_n[a][i] * u[i] for i in range(n)) for a in range(4))
    return Allocation(tuple(u), ach, (roll, pitch, yaw, thrust))


def mixer(vehicle):
    """(mix, eff_n, per-unit) of the mission's [vehicle]: PX4's normalised mix and effectiveness
    as nested tuples, and the physical torque (N m, FRD) and thrust (N) of one normalised unit
    per axis (mission.airframe.torque_per_unit_nm)."""
    mix, eff_n, _eff = AF.allocation_matrices(
        AF.quad_x_rotors(vehicle.arm_radius_m, vehicle.rotor_km_m), vehicle.max_thrust_n / 4.0)
    return (tuple(tuple(float(x) for x in row) for row in mix),
            tuple(tuple(float(x) for x in row) for row in eff_n),
            AF.torque_per_unit_nm(vehicle))


def allocate_wrench(vehicle, airmode: int, torque_nm, thrust_n, _mixer=None):
    """The allocation of a physical demand: body torque torque_nm (FRD N m, the rotors' share)
    and collective thrust thrust_n (N). Returns (Allocation, achieved torque N m, achieved thrust
    N). _mixer: `mixer(vehicle)` computed once by the caller (it is the same for every demand)."""
    mix, eff_n, unit = _mixer or mixer(vehicle)
    a = allocate(mix, eff_n, torque_nm[0] / unit[0], torque_nm[1] / unit[1],
                 torque_nm[2] / unit[2], thrust_n / unit[3], airmode)
    return (a, tuple(a.achieved[k] * unit[k] for k in range(3)), a.achieved[3] * unit[3])
