"""The airframe model both sides share: PX4's quad-X control allocation and its thrust curves.

Used by the plant's PX4 autopilot (sitl_plant/px4.py) and the offboard (offboard/px4_model.py);
PX4 source: docs/px4.md and docs/DEVNOTES.md "Stock PX4 below the offboard". Body FRD, thrust
along -z. Plain Python (numpy at set-up only); scalar functions compile unchanged with numba.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

__all__ = ["ROLL", "PITCH", "YAW", "THRUST", "quad_x_rotors", "rotors_of", "Rotor",
           "allocation_matrices", "torque_per_unit_nm", "thrust_curve", "thrust_curve_inverse",
           "hover_thrust", "px4_airframe_params"]

ROLL, PITCH, YAW, THRUST = 0, 1, 2, 3
"""Axes of the allocation: normalised roll, pitch, yaw torque and thrust (up, = -thrust_body z)."""

FLT_EPSILON = 1.1920929e-07


def quad_x_rotors(arm_m: float, km_m: float):
    """PX4's quad X (e.g. the x500) with the rotors at the arm ends, arm_m from the centre:
    rotor 0 front right CCW, 1 rear left CCW, 2 front left CW, 3 rear right CW, as
    ((px, py, km), ...) body FRD m and PX4's signed CA_ROTORi_KM (+ counter-clockwise)."""
    a = arm_m / math.sqrt(2.0)
    return ((a, a, km_m), (-a, -a, km_m), (a, -a, -km_m), (-a, a, -km_m))


class Rotor(NamedTuple):
    """One rotor as PX4's control allocation declares it: position body FRD m, km the signed
    CA_ROTORi_KM (m; + counter-clockwise seen from above), ct_n its thrust at command 1, N."""
    px_m: float
    py_m: float
    km_m: float
    ct_n: float

    @property
    def spin(self) -> str:
        """"ccw" or "cw" seen from above (PX4: positive CA_ROTORi_KM is counter-clockwise)."""
        return "ccw" if self.km_m > 0.0 else "cw"


def rotors_of(vehicle) -> tuple:
    """The rotors of the mission's [vehicle], in PX4's order (CA_ROTOR0..3 = motor outputs 1..4
    = HIL_ACTUATOR_CONTROLS controls[0..3]): the quad X of `quad_x_rotors` at the arm ends
    (arm_radius_m from the centre), each ct_n = max_thrust_n / 4. The one source of the rotor
    geometry for the plant's allocation, its motor model as PX4's simulator and the PX4
    parameters (`px4_airframe_params`)."""
    ct = vehicle.max_thrust_n / 4.0
    return tuple(Rotor(px, py, km, ct)
                 for px, py, km in quad_x_rotors(vehicle.arm_radius_m, vehicle.rotor_km_m))


def hover_thrust(vehicle, thr_mdl_fac: float) -> float:
    """PX4's normalised collective hover thrust for the vehicle: the allocated thrust fraction u
    whose motor command x = thrust_curve_inverse(u, THR_MDL_FAC) gives, through the motors' true
    curve ([vehicle] motor_thrust_curve), m g / max_thrust_n (equal to that ratio when
    THR_MDL_FAC matches the curve): `mission.model.hover_thrust_norm`, the one formula."""
    from aerotool.mission.model import G_M_S2, hover_thrust_norm

    want = vehicle.mass_kg * G_M_S2 / vehicle.max_thrust_n
    if not 0.0 < want < 1.0:
        raise ValueError(f"hover_thrust: m g / max_thrust_n = {want:g} is outside (0, 1)")
    return hover_thrust_norm(vehicle.mass_kg, vehicle.max_thrust_n, vehicle.motor_thrust_curve,
                             thr_mdl_fac)


def px4_airframe_params(mission) -> dict:
    """The PX4 parameters that declare the mission's airframe to a real PX4 (name -> value, PX4's
    names and units): CA_AIRFRAME 0 (multirotor), CA_ROTOR_COUNT, CA_ROTORi_PX / _PY / _PZ (body
    FRD m), _KM (m, signed), _CT (N at full command), PWM_MAIN_FUNC1..n = Motor1..n (101..),
    THR_MDL_FAC ([px4] THR_MDL_FAC: the same value the replica runs) and MPC_THR_HOVER from mass
    and thrust: the mission's [px4] MPC_THR_HOVER, derived by `hover_thrust` when the mission
    leaves it out, so real PX4 and the replica fly the same value. The plant as PX4's simulator maps
    HIL_ACTUATOR_CONTROLS controls[i] to rotor i of `rotors_of`, so both read one geometry.
    Apply PWM_MAIN_FUNCi only at PX4's start (a startup parameter file): set while PX4 runs,
    even to its current value, it stops PX4's simulator outputs for good (verified with PX4
    SITL, docs/px4.md); the others take effect at run time too."""
    v = mission.vehicle
    rotors = rotors_of(v)
    out: dict = {"CA_AIRFRAME": 0, "CA_ROTOR_COUNT": len(rotors)}
    for i, r in enumerate(rotors):
        out[f"CA_ROTOR{i}_PX"] = float(r.px_m)
        out[f"CA_ROTOR{i}_PY"] = float(r.py_m)
        out[f"CA_ROTOR{i}_PZ"] = 0.0
        out[f"CA_ROTOR{i}_KM"] = float(r.km_m)
        out[f"CA_ROTOR{i}_CT"] = float(r.ct_n)
    for i in range(len(rotors)):
        out[f"PWM_MAIN_FUNC{i + 1}"] = 101 + i
    fac = float(mission.px4.THR_MDL_FAC)
    out["THR_MDL_FAC"] = fac
    out["MPC_THR_HOVER"] = float(mission.px4.MPC_THR_HOVER)
    return out


def allocation_matrices(rotors, ct_n: float, normalize: bool = True):
    """(mix, eff_n, eff) of rotors pointing up, ct_n the thrust of one rotor at full command, N.
    normalize: PX4's normalisation of the mix for multirotors (False: the plain pseudo-inverse,
    as PX4's own allocator tests set it up).

    mix[motor, axis]: PX4's normalised mix (u = mix @ c); eff_n[axis, motor]: the normalised
    control that motor thrust fractions u achieve (eff_n @ u); eff[axis, motor]: physical torque
    N m and thrust N per unit u (rotor thrust ct_n u)."""
    n = len(rotors)
    eff = np.zeros((4, n))
    for i, (px, py, km) in enumerate(rotors):
        # moment = ct p x axis - ct km axis, axis = (0, 0, -1); thrust ct along -z
        eff[:, i] = (-ct_n * py, ct_n * px, ct_n * km, ct_n)
    mix = np.linalg.pinv(eff)
    if not normalize:
        return mix, eff.copy(), eff
    nz_r = int(np.sum(np.abs(eff[ROLL]) > 1e-6))
    nz_p = int(np.sum(np.abs(eff[PITCH]) > 1e-6))
    roll_scale = math.sqrt(float(mix[:, ROLL] @ mix[:, ROLL]) / (nz_r / 2.0))
    pitch_scale = math.sqrt(float(mix[:, PITCH] @ mix[:, PITCH]) / (nz_p / 2.0))
    scale = np.empty(4)
    scale[ROLL] = scale[PITCH] = max(roll_scale, pitch_scale)
    scale[YAW] = float(np.max(mix[:, YAW]))
    col = np.abs(mix[:, THRUST])
    scale[THRUST] = float(np.mean(col[col > 1e-6]))
    mix_n = mix / scale
    mix_n[np.abs(mix_n) < 1e-3] = 0.0
    return mix_n, eff * scale[:, None], eff


def torque_per_unit_nm(vehicle):
    """Physical body torque (FRD N m) of one unit of PX4's normalised roll, pitch, yaw torque for
    the mission's [vehicle] (no saturation), and the thrust (N) of one unit of normalised thrust."""
    mix, _, eff = allocation_matrices(quad_x_rotors(vehicle.arm_radius_m, vehicle.rotor_km_m),
                                      vehicle.max_thrust_n / 4.0)
    phys = eff @ mix
    return (float(phys[ROLL, ROLL]), float(phys[PITCH, PITCH]), float(phys[YAW, YAW]),
            float(phys[THRUST, THRUST]))


def thrust_curve(x, a):
    """Relative thrust of a motor at command x in [0, 1]: a x^2 + (1 - a) x (PX4's model)."""
    return a * x * x + (1.0 - a) * x


def thrust_curve_inverse(control, fac):
    """FunctionMotors::updateValues: the command x with fac x^2 + (1 - fac) x = control."""
    if FLT_EPSILON < fac <= 1.0:
        b = 1.0 - fac
        tmp1 = b / (2.0 * fac)
        tmp2 = b * b / (4.0 * fac * fac)
        if control > FLT_EPSILON:
            return -tmp1 + math.sqrt(tmp2 + control / fac)
        if control < -FLT_EPSILON:
            return tmp1 - math.sqrt(tmp2 - control / fac)
    return control
