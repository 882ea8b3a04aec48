"""The plant kernels' declarations: the records, the codes and the named constants.

Every state, parameter set and output the plant's kernels work on is declared here once: the
records (`mission.jit.Record`: name, shape, unit, meaning; numpy structured rows when compiled,
`__slots__` rows interpreted) BODY, BODY_PARAMS, EVENT, SENSED, SENSOR_PARAMS, RING, TRUTH,
RATE_STATE and RATE_PARAMS (the rate loop's, the autopilot's tables R and RP). The law
modules (rng, contact, rigid_body, sensing, rate_loop, tick) import them. Frames: world NED,
body FRD, quaternion wxyz body -> NED; SI units, times in us.
"""

from __future__ import annotations

from aerotool.mission.jit import Record, b1, f8, i8

# ---------------------------------------------------------------------------------------------
# named constants (the physics', the rate loop's; physics.py and autopilot.py re-export them)

LANDED_SPEED_M_S = 0.1
"""`landed` needs |xdot| below this, m/s."""
LANDED_RATE_RAD_S = 0.3
"""`landed` needs |omega| below this, rad/s."""
PID_I_LIMIT_FRACTION = 0.3
"""Rate PID integrator limit, fraction of max torque."""
GAMMA_H_MAX = 2.5       # h * (damping-rate bound) per substep
OMEGA_H_MAX = 0.5       # h * (stiffness bound)^(1/2) per substep
MAX_SUBSTEPS = 256
NEAR_MARGIN_M = 2e-3    # contact is evaluated in the stages when closer than travel + this


CHANNELS = ("gyro", "accel", "position", "velocity", "attitude", "rate", "force", "torque")
"""Names of the independent random streams (rows of RNG, in this order)."""
CH_GYRO, CH_ACCEL, CH_POS, CH_VEL, CH_ATT, CH_RATE, CH_FORCE, CH_TORQUE = range(len(CHANNELS))

# event codes (physics.EVENT_KINDS names them)
EV_COLL_BODY, EV_COLL_GROUND, EV_HARD, EV_CONTACT, EV_LOST, EV_SATURATED = 1, 2, 3, 4, 5, 6
SAT_AXES = ("roll", "pitch", "yaw", "thrust")
"""S_SAT_STEPS / EV_SATURATED axis order: roll, pitch, yaw torque, collective thrust."""
EV_MAX = 16
"""Rows of the event table (events of one period)."""
SURFACE_PLANE, SURFACE_SPHERE, SURFACE_CYLINDER = 0, 1, 2
"""BODY_PARAMS.surface_kind codes."""

# ---------------------------------------------------------------------------------------------
# the records

BODY = Record("BodyState", (
    f8("pos", "m", "centre of mass, world NED", 3),
    f8("vel", "m/s", "its velocity, NED", 3),
    f8("quat", "", "attitude (w, x, y, z), body FRD -> NED, normalised", 4),
    f8("omega", "rad/s", "body rates, FRD", 3),
    f8("thrust_n", "N", "actual collective thrust after clamp and motor lag"),
    f8("torque_frd_nm", "N m", "actual control torque after clamp and lag, FRD", 3),
    f8("wrench", "N, N m", "contact wrench at the state: force world NED (3), torque about the "
       "CoM body FRD (3)", 6),
    b1("near", "a contact is present or reachable within the step: the RK4 stages evaluate "
       "contact"),
    f8("gamma_bound", "1/s", "substep rule: bound of the contact damping rates"),
    f8("omega2_bound", "1/s^2", "substep rule: bound of the contact stiffness omega_n^2"),
    f8("horizon_s", "s", "the step length the bounds were computed for"),
    b1("collision_prev", "collision at the previous derive (event edges)"),
    b1("on_ground_prev", "on_ground at the previous derive"),
    b1("in_contact_prev", "in_contact at the previous derive"),
    f8("lag_dt_s", "s", "the step length lag_a was computed for (-1: none)"),
    f8("lag_a", "", "motor lag factor exp(-dt / tau) for lag_dt_s"),
    i8("substeps", "RK4 substeps of the last step"),
    f8("tip_ned_m", "m", "tool tip y = x + R d, NED", 3),
    f8("tip_vel_ned_m_s", "m/s", "tool tip velocity xdot + R (omega x d), NED", 3),
    f8("h_m", "m", "signed distance of the tip to the surface (> 0 free side)"),
    f8("normal_ned", "", "surface normal at the tip (grad h), NED", 3),
    f8("contact_force_ned_n", "N", "f_e, the environment's force on the tool tip, NED", 3),
    f8("contact_force_frd_n", "N", "R^T f_e, the same in body FRD (the F/T sensor's frame)", 3),
    f8("contact_torque_frd_nm", "N m", "tau_c = d x R^T f_e, FRD", 3),
    f8("ground_force_ned_n", "N", "the ground's force on the feet and arm ends, NED (wrench's "
       "scratch: the tool's N and slip)", 3),
    f8("body_contact_force_ned_n", "N", "the work surface's force on the body's contact points, "
       "NED", 3),
    f8("body_n_max_n", "N", "their largest normal force"),
    f8("body_slip_min_m_s", "m/s", "their least slip"),
    b1("in_contact", "h_m < 0 (the tip penetrates the compliant surface)"),
    b1("on_ground", "a landing-gear foot touches the ground"),
    i8("feet_in_contact", "feet touching the ground"),
    b1("landed", ">= 3 feet down and at rest (LANDED_SPEED_M_S, LANDED_RATE_RAD_S)"),
    b1("collision", "body sphere on the surface, an arm end or the CoM on the ground"),
    f8("specific_force_frd_m_s2", "m/s^2", "R^T (xddot - g e3), what an accelerometer "
       "measures, FRD", 3),
    f8("external_force_ned_n", "N", "extra force on the centre of mass (an input), NED", 3),
    i8("saturated_steps", "physics steps with roll, pitch, yaw torque / thrust at a limit "
       "(SAT_AXES)", 4),
), "The physics' state (one row): the RK4 state, the actuators, the derived contact quantities "
   "and flags, the substep rule's bounds, the external force input.")

BODY_PARAMS = Record("BodyParams", (
    f8("mass_kg", "kg", "vehicle mass m"),
    f8("inv_mass_1_kg", "1/kg", "1 / m"),
    f8("g_m_s2", "m/s^2", "gravity"),
    f8("inertia_kg_m2", "kg m^2", "diagonal inertia J, FRD", 3),
    f8("inv_inertia", "1/(kg m^2)", "1 / J", 3),
    f8("gyro_c", "kg m^2", "(Jz - Jy, Jx - Jz, Jy - Jx)", 3),
    f8("tip_offset_frd_m", "m", "tool tip d, body FRD", 3),
    i8("surface_kind", "SURFACE_PLANE, SURFACE_SPHERE or SURFACE_CYLINDER"),
    f8("surface", "m", "plane n[3], c | centre[3], r", 4),
    f8("tool_contact", "", "work surface K N/m, c N s/m, mu, v_stick m/s", 4),
    f8("ground_contact", "", "each ground point's K N/m, c N s/m, mu, v_stick m/s", 4),
    f8("points_frd_m", "m", "[8 x 3] feet 0-3, arm ends 4-7, body FRD", 24),
    f8("sxy_m", "m", "|x| = |y| of the feet and arm ends"),
    f8("landing_gear_m", "m", "landing gear height"),
    f8("ground_reach_m", "m", "|foot| from the CoM"),
    f8("mobility_tool", "1/kg", "the tool tip's contact mobility bound"),
    f8("lever_feet", "1/kg", "the feet's angular mobility bound"),
    f8("lever_all", "1/kg", "the feet's and arm ends' angular mobility bound"),
    f8("tip_reach_m", "m", "|d|"),
    f8("arm_radius_m", "m", "body sphere radius (arm ends)"),
    f8("hard_landing_m_s", "m/s", "touch-down faster than this is an event"),
    f8("max_thrust_n", "N", "thrust clamp"),
    f8("max_torque_nm", "N m", "torque clamp per axis, FRD", 3),
    f8("motor_tau_s", "s", "first-order motor lag (0: ideal)"),
    f8("drag_n_s_m", "N s/m", "linear drag on the CoM velocity (still air)"),
    f8("angular_damping_nm_s_rad", "N m s/rad", "angular damping on the body rate"),
), "The physics' constants (one row; physics.Physics fills it from the mission).")

EVENT = Record("PhysicsEvent", (
    i8("j", "the physics step it happened at"),
    i8("code", "EV_* code"),
    f8("values", "", "three numbers (physics.Physics.decode_events reads them per code)", 3),
), "One physics event (a table of EV_MAX rows per period).")

SENSED = Record("Sensed", (
    f8("gyro_frd_rad_s", "rad/s", "latest IMU gyro sample, FRD", 3),
    f8("accel_frd_m_s2", "m/s^2", "latest IMU accelerometer sample (specific force), FRD", 3),
    f8("wrench_t_us", "us", "latest tool force/torque sample: its time stamp"),
    f8("force_frd_n", "N", "its force (the environment on the tool), FRD", 3),
    f8("torque_frd_nm", "N m", "its torque about the tip, FRD", 3),
    f8("est_pos_ned_m", "m", "latest estimate: position, NED", 3),
    f8("est_vel_ned_m_s", "m/s", "velocity, NED", 3),
    f8("est_quat", "", "attitude (w, x, y, z), body FRD -> NED", 4),
    f8("est_rate_frd_rad_s", "rad/s", "body rates, FRD", 3),
    i8("ring_head", "the force/torque delay ring: index of its oldest sample"),
    i8("ring_count", "samples it holds"),
), "The sensors' latest samples and the delay ring's indices (one row; sitl_plant.sensors).")
SENSOR_PARAMS = Record("SensorParams", (
    f8("sigma", "", "noise standard deviation per channel (CHANNELS order; SI units of each)",
       len(CHANNELS)),
    f8("force_bias_n", "N", "force sensor bias, FRD", 3),
    f8("force_delay_us", "us", "force sensor delay"),
), "The sensors' constants (one row).")
RING = Record("WrenchSample", (
    f8("t_us", "us", "sample time"),
    f8("force_frd_n", "N", "force, FRD", 3),
    f8("torque_frd_nm", "N m", "torque, FRD", 3),
), "One force/torque sample of the delay ring (a table of its capacity).")
RATE_PID, RATE_PAPER, RATE_PX4 = 0, 1, 2
"""RATE_PARAMS.mode: [plant] rate_controller pid | paper | px4."""

RATE_STATE = Record("RateLoopState", (
    b1("armed", "armed (motors run)"),
    b1("landed", "the land detector (the physics' `landed`)"),
    f8("thrust_cmd", "N", "collective thrust command"),
    f8("wd0", "rad/s", "w_d at substep 0 of the period: w_d(i) = wd0 + i dwd, FRD", 3),
    f8("dwd", "rad/s", "w_d increment per substep, FRD", 3),
    f8("wff", "rad/s^2", "wdot feed-forward, FRD", 3),
    f8("pid_int", "N m", "the PID's integrator, FRD", 3),
    f8("prev_gyro", "rad/s", "the PID's previous gyro sample, FRD", 3),
    b1("has_prev", "prev_gyro holds a sample"),
    f8("sw_sub", "", "a setpoint arriving inside the period (PX4's loop): the substep from "
       "which sw_wd / sw_thrust_n replace wd0 / thrust_cmd (0: none)"),
    f8("sw_wd", "rad/s", "that setpoint's body rates, FRD", 3),
    f8("sw_thrust_n", "N", "its collective thrust"),
), "The plant's rate loop's state (one row; the autopilot's): the held setpoint and its ramp, "
   "the PID's state. PX4's rate loop keeps its own (sitl_plant.px4 STATE).")
RATE_PARAMS = Record("RateLoopParams", (
    i8("mode", "RATE_PID, RATE_PAPER or RATE_PX4"),
    f8("beta", "1/s", "the paper's rate-loop gain beta"),
    f8("j", "kg m^2", "diagonal inertia J, FRD", 3),
    f8("tip_offset", "m", "tool tip d, body FRD", 3),
    f8("pid_p", "N m s/rad", "the PID's P gains (roll, pitch, yaw)", 3),
    f8("pid_i", "N m/rad", "its I gains", 3),
    f8("pid_d", "N m s^2/rad", "its D gains", 3),
    f8("torque_max", "N m", "max torque per axis (the integrator's limit), FRD", 3),
    f8("dt", "s", "the physics step"),
    i8("px4_div", "physics steps per PX4 rate-loop tick (PX4's loop)"),
), "The plant's rate loop's constants (one row; the autopilot's). PX4's rate loop keeps its own "
   "(sitl_plant.px4 PARAMS).")
TRUTH = Record("Truth", (
    f8("position_ned_m", "m", "centre of mass, NED", 3),
    f8("velocity_ned_m_s", "m/s", "its velocity, NED", 3),
    f8("quaternion_wxyz", "", "attitude, body FRD -> NED", 4),
    f8("body_rates_frd_rad_s", "rad/s", "body rates, FRD", 3),
    f8("tool_tip_ned_m", "m", "tool tip, NED", 3),
    f8("tool_tip_velocity_ned_m_s", "m/s", "tool tip velocity, NED", 3),
    f8("contact_force_ned_n", "N", "the environment's force on the tool tip, NED", 3),
    f8("h_m", "m", "signed distance of the tip to the surface"),
    f8("surface_normal_ned", "", "surface normal at the tip, NED", 3),
    f8("in_contact", "", "1.0: the tip is in contact"),
    f8("collision", "", "1.0: a collision"),
    f8("body_contact_force_ned_n", "N", "the work surface's force on the body, NED", 3),
    f8("ground_force_ned_n", "N", "the ground's force on the feet and arm ends, NED", 3),
    f8("saturated_steps", "", "physics steps so far at each actuator limit (SAT_AXES)", 4),
), "A /truth record as numbers (`tick.pack_truth`; `tick.truth_record` makes docs/LOG.md's dict: "
   "the same names). Every field f8, so a row reads as floats.")
TRUTH_SIZE = TRUTH.dtype.itemsize // 8
"""Floats in a TRUTH row."""
