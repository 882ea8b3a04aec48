"""The vehicle's motors as PX4's simulator has to model them (pure): motor commands in [0, 1]
(HIL_ACTUATOR_CONTROLS controls[0..3]) -> rotor thrusts by the physical thrust curve -> the
body wrench the physics integrates.

One rotor geometry: mission.airframe.rotors_of (PX4's CA_ROTORi order, positions, spin and km,
the same the PX4 parameters declare). Rotor i at command x gives ct_n c(x) along body -z, c(x) =
a x^2 + (1 - a) x with a = [vehicle] motor_thrust_curve (the curve PX4's THR_MDL_FAC describes);
its moment about the centre of mass is p_i x (0, 0, -T_i) plus the drag reaction km_i T_i about
body z (PX4's effectiveness: positive km = counter-clockwise rotor, positive yaw reaction). The
motor time constant ([vehicle] motor_time_constant_s) is the physics' first-order actuator lag
(kernels.physics_step): the wrench is linear in the rotor thrusts, so lagging it is lagging
every rotor's thrust. Body FRD, N, N m.
"""

from __future__ import annotations

from aerotool.mission.airframe import thrust_curve

__all__ = ["rotor_thrusts_n", "motor_wrench"]


def rotor_thrusts_n(commands, rotors, curve_a: float) -> tuple:
    """Thrust of each rotor, N, at its command x in [0, 1] (clamped)."""
    out = []
    for x, r in zip(commands, rotors):
        x = 0.0 if not x > 0.0 else (1.0 if x > 1.0 else float(x))
        out.append(r.ct_n * thrust_curve(x, curve_a))
    return tuple(out)


def motor_wrench(commands, rotors, curve_a: float):
    """(thrust_n, (tau_x, tau_y, tau_z)): the collective thrust along body -z, N, and the body
    torque FRD, N m, of the rotors at their commands."""
    thrust = tx = ty = tz = 0.0
    for t, r in zip(rotor_thrusts_n(commands, rotors, curve_a), rotors):
        thrust += t
        tx += -r.py_m * t        # (px, py, 0) x (0, 0, -T) = (-py T, px T, 0)
        ty += r.px_m * t
        tz += r.km_m * t
    return thrust, (tx, ty, tz)
