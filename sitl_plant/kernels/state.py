"""The plant kernels' declarations: the arrays' layouts, the codes and the named constants.

Every array the plant's kernels work on is laid out here once (`mission.jit.layout`: the offsets
`S_POS`, `S_VEL`, ...); the law modules (rng, contact, rigid_body, sensing, rate_loop, tick)
import them. Frames: world NED, body FRD, quaternion wxyz body -> NED; SI units, times in us.
"""

from __future__ import annotations

from mission.jit import layout

from .. import px4 as X4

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

# ---------------------------------------------------------------------------------------------
# layouts

S_SIZE = layout(globals(), "S_", [
    ("POS", 3), ("VEL", 3), ("QUAT", 4), ("OMEGA", 3),   # contiguous: the RK4 state, 13
    ("THRUST", 1),             # actual thrust after clamp and lag, N
    ("TORQUE", 3),             # actual torque, FRD N m
    ("WRENCH", 6),             # contact wrench at the state (F world N, T body N m)
    ("NEAR", 1), ("GAMMA_BOUND", 1), ("OMEGA2_BOUND", 1), ("HORIZON", 1),   # substep rule
    ("COLLISION_PREV", 1), ("ON_GROUND_PREV", 1), ("IN_CONTACT_PREV", 1),   # event edges
    ("LAG_DT", 1), ("LAG_A", 1),                         # motor lag factor for dt
    ("SUBSTEPS", 1),
    ("TIP", 3), ("TIP_VEL", 3), ("H", 1), ("NORMAL", 3),
    ("F_NED", 3),              # contact force on the tool, NED N
    ("F_FRD", 3),              # ... in body FRD
    ("TAU_C", 3),              # its torque about the CoM, FRD N m
    ("F_GROUND", 3),           # ground force on the feet and arm ends, NED N
    ("F_BODY", 3),             # work-surface force on the body's contact points, NED N
    ("BODY_N", 1), ("BODY_SLIP", 1),   # their largest normal force, N, and least slip, m/s
    ("IN_CONTACT", 1), ("ON_GROUND", 1), ("FEET", 1), ("LANDED", 1), ("COLLISION", 1),
    ("SPECIFIC_FORCE", 3),     # FRD m/s^2
    ("F_EXT", 3),              # external force, NED N (an input)
    ("SAT_STEPS", 4),          # physics steps with roll, pitch, yaw torque / thrust at a limit
])
P_SIZE = layout(globals(), "P_", [
    ("MASS", 1), ("INV_MASS", 1), ("G", 1), ("J", 3), ("INV_J", 3),
    ("GYRO_C", 3),             # (Jz - Jy, Jx - Jz, Jy - Jx)
    ("TIP_OFFSET", 3),         # d, FRD m
    ("SURF_KIND", 1),          # 0 plane, 1 sphere, 2 cylinder
    ("SURF", 4),               # plane n[3], c | centre[3], r
    ("TOOL", 4),               # K, c, mu, v_stick of the work surface
    ("GROUND", 4),             # ... of each ground point
    ("PTS", 24),               # [8 x 3] feet 0-3, arm ends 4-7, body FRD m
    ("SXY", 1),                # |x| = |y| of the feet and arm ends, m
    ("LG", 1),                 # landing gear height, m
    ("GROUND_REACH", 1),       # |foot| from the CoM, m
    ("MOB_TOOL", 1), ("LEVER_FEET", 1), ("LEVER_ALL", 1),   # contact mobility bounds
    ("TIP_REACH", 1), ("ARM_RADIUS", 1), ("HARD_LANDING", 1),
    ("THRUST_MAX", 1), ("TORQUE_MAX", 3), ("MOTOR_TAU", 1),
    ("KDV", 1),                # linear drag on the CoM velocity (still air), N s/m
    ("KDW", 1),                # angular damping on the body rate, N m s/rad
])
EV_SIZE = layout(globals(), "EV_", [("J", 1), ("CODE", 1), ("VALUES", 3)])
SN_SIZE = layout(globals(), "SN_", [
    ("GYRO", 3), ("ACCEL", 3),                           # latest IMU sample
    ("WRENCH_T", 1), ("FORCE", 3), ("TORQUE", 3),        # latest tool sensor sample (us, N, N m)
    ("EPOS", 3), ("EVEL", 3), ("EQUAT", 4), ("ERATE", 3),   # latest estimate
])
SP_SIZE = layout(globals(), "SP_", [
    ("SIGMA", len(CHANNELS)),  # noise std per channel (CHANNELS order)
    ("BIAS", 3),               # force bias, N
    ("DELAY", 1),              # force delay, us
])
BUF_SIZE = layout(globals(), "BUF_", [("T", 1), ("FORCE", 3), ("TORQUE", 3)])
R_SIZE = layout(globals(), "R_", [
    ("ARMED", 1), ("LANDED", 1),
    ("THRUST_CMD", 1),         # collective thrust command, N
    ("WD0", 3), ("DWD", 3),    # w_d(i) = wd0 + i dwd over the substeps, FRD rad/s
    ("WFF", 3),                # wdot feed-forward, rad/s^2
    ("PID_INT", 3), ("PREV_GYRO", 3), ("HAS_PREV", 1),   # PID state
    ("PX4", X4.X_SIZE),        # PX4's rate loop (sitl_plant.px4 X layout)
    # a setpoint arriving inside the period (PX4 loop): WD0 and THRUST_CMD are held for the
    # substeps before SW_SUB, then SW_WD / SW_THRUST (N) from substep SW_SUB on; SW_SUB 0: none
    ("SW_SUB", 1), ("SW_WD", 3), ("SW_THRUST", 1),
])
RP_SIZE = layout(globals(), "RP_", [
    ("MODE", 1),               # RATE_PID, RATE_PAPER or RATE_PX4
    ("BETA", 1), ("J", 3), ("TIP_OFFSET", 3),
    ("PID_P", 3), ("PID_I", 3), ("PID_D", 3), ("TORQUE_MAX", 3),
    ("DT", 1),                 # physics step, s
    ("PX4", X4.Q_SIZE),        # PX4's rate-loop constants (sitl_plant.px4 Q layout)
    ("PX4_DIV", 1),            # physics steps per PX4 rate-loop tick
])
TRUTH_SIZE = layout(globals(), "TR_", [
    ("POS", 3), ("VEL", 3), ("QUAT", 4), ("OMEGA", 3), ("TIP", 3), ("TIP_VEL", 3),
    ("F_NED", 3), ("H", 1), ("NORMAL", 3), ("IN_CONTACT", 1), ("COLLISION", 1),
    ("F_BODY", 3), ("F_GROUND", 3),
    ("SAT", 4),                # S_SAT_STEPS: physics steps so far at each actuator limit
])
"""A /truth record packed as numbers (`pack_truth`; `truth_record` names them as LOG.md does)."""
RATE_PID, RATE_PAPER, RATE_PX4 = 0.0, 1.0, 2.0
"""RP_MODE: [plant] rate_controller pid | paper | px4."""


