"""The mission model: a mission TOML file loaded into typed, immutable objects.

Every field has a unit (in its name or doc) and a default; loading is strict (one-line
`MissionError`, exit 2). Rules and bounds: docs/DEVNOTES.md "mission/" and "Hard edges";
frames and conventions: docs/ARCHITECTURE.md. Pure except `load_mission` (one read).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "MissionError",
    "Mission",
    "Meta",
    "Vehicle",
    "Tool",
    "Surface",
    "Ground",
    "Sensors",
    "Plant",
    "Controller",
    "Task",
    "Link",
    "Origin",
    "Simulator",
    "Run",
    "load_mission",
    "parse_mission",
    "default_mission_path",
    "mission_fields",
    "hover_thrust_norm",
    "tool_offset_error",
    "seed_error",
]

G_M_S2 = 9.81
"""Gravitational acceleration used everywhere in aerotool, m/s^2."""

MAX_ABS_NUMBER = 1e6
"""Every number in a mission file (floats, list items, waypoints) is finite and |x| <= this: far
beyond any sane value in SI units, and far below where the float arithmetic of the cores
overflows (a point at 1e308 would)."""
MAX_INTEGER = 2**31 - 1
"""Every integer in a mission file is in [-MAX_INTEGER, MAX_INTEGER]."""
MIN_RADIUS_M = 0.01
"""[surface] radius_m of a sphere or cylinder: at least 1 cm. The tangential coordinates are
angles on it (THEORY 2.4), the tangential bar's 5 mm is 0.005 / r rad and (13)'s gains are per
radian: a radius of microns makes them meaningless (a radius of 1e-300 m overflows them), and a
surface smaller than the tool tip's travel in one control period (the approach creeps at 5 cm/s,
0.5 mm per 10 ms period) is not one the tip can follow."""
MIN_D3_M = 0.01
"""[tool] tip_offset_frd_m: |d3| >= 1 cm. Decoding (17) divides by d3 and the internal dynamics'
fast mode is sqrt(g / |d3|) (THEORY 7): 31 rad/s (5 Hz) at 1 cm, 990 rad/s (158 Hz) at 10 um,
beyond what a 100 Hz control loop (ODOMETRY at PX4's EKF rate) can act on."""
MAX_TOOL_M = 10.0
"""[tool] tip_offset_frd_m: |d| <= 10 m (a rigid tool on a quadrotor; the analysis' numbers
overflow long before 1e308)."""
MAX_STRING_CHARS = 4096
"""The longest string a mission field may hold (a description is notes, not a payload)."""
MAX_NAME_CHARS = 64
"""[mission] name: at most this many characters; it names the log file (logs/<name>-<time>.mcap),
so it is one plain file-name part: no path separator, no control character, not starting with a
dot (no "..", no hidden file)."""
MAX_LIST_ITEMS = 1000
"""The most items a list field may hold (waypoints)."""
MAX_MISSION_FILE_BYTES = 1_000_000
"""A mission file larger than this is refused before it is parsed."""


class MissionError(ValueError):
    """A mission file is wrong. `str(err)` is the one-line message for the user."""


def F(default: Any, doc: str, *, lo: float | None = None, hi: float | None = None,
      lo_open: bool = False, hi_open: bool = False, choices: tuple[str, ...] | None = None,
      length: int | None = None) -> Any:
    """A mission field: default, doc (with unit) and validation bounds."""
    meta = {"doc": doc, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open,
            "choices": choices, "length": length}
    if isinstance(default, (list, tuple)):
        return field(default=tuple(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Meta:
    """[mission]: what this mission is."""
    name: str = F("wall", f"short name, used in log file names: 1..{MAX_NAME_CHARS} characters, "
                          "no path separator or control character, no leading dot")
    description: str = F("", f"free text (at most {MAX_STRING_CHARS} characters)")


@dataclass(frozen=True)
class Vehicle:
    """[vehicle]: the quadrotor rigid body and its actuators."""
    mass_kg: float = F(1.5, "total mass m, kg", lo=0.0, lo_open=True)
    inertia_kg_m2: tuple[float, ...] = F((0.03, 0.03, 0.05),
                                         "diagonal of J in body FRD, kg m^2", lo=0.0, lo_open=True,
                                         length=3)
    arm_radius_m: float = F(0.2, "radius of the body sphere used for collisions, m",
                            lo=0.0, lo_open=True)
    landing_gear_height_m: float = F(0.1, "height of the landing-gear feet below the centre of "
                                          "mass (body +z), m", lo=0.0, lo_open=True)
    max_thrust_n: float = F(36.0, "maximum collective thrust lambda_max, N (T/W 2.4: at 30 N "
                                  "pushing 6 N with the default tool needs a motor above 100 % "
                                  "through PX4's mixer, docs/px4_control.md)",
                            lo=0.0, lo_open=True)
    max_torque_nm: tuple[float, ...] = F((2.0, 2.0, 1.0), "torque limits |tau_i| in body FRD, N m",
                                         lo=0.0, lo_open=True, length=3)
    motor_time_constant_s: float = F(0.0, "first-order lag of thrust and torque, s (0 = ideal)",
                                     lo=0.0)
    drag_n_s_m: float = F(1.0, "linear aerodynamic drag -k v on the centre of mass, v its NED "
                               "velocity relative to still air, N s/m (PX4 SIH's SIH_KDV default; "
                               "0 = none)", lo=0.0)
    angular_damping_nm_s_rad: float = F(0.025, "aerodynamic damping torque -k omega about the "
                                               "centre of mass, omega the body FRD rate, "
                                               "N m s/rad (PX4 SIH's SIH_KDW default; 0 = none)",
                                        lo=0.0)
    rotor_km_m: float = F(0.05, "quad X rotors (at the arm ends, arm_radius_m from the centre): "
                                "yaw moment per newton of rotor thrust, m (PX4 CA_ROTORi_KM)",
                          lo=0.0, lo_open=True, hi=1.0)
    motor_thrust_curve: float = F(0.3, "the motors' true thrust curve: a rotor gives "
                                       "max_thrust_n / 4 * (a x^2 + (1 - a) x) at command x in "
                                       "[0, 1] (PX4's THR_MDL_FAC compensates it when equal)",
                                  lo=0.0, hi=1.0)


@dataclass(frozen=True)
class Tool:
    """[tool]: the rigid, light tool."""
    tip_offset_frd_m: tuple[float, ...] = F((0.35, 0.0, -0.3),
                                            "tool-tip offset d from the centre of mass in body FRD, "
                                            "m (d3 < 0: tip above the centre of mass)", length=3)


@dataclass(frozen=True)
class Surface:
    """[surface]: the work surface h(y) = 0 as a signed distance (docs/THEORY.md 2.4), h > 0 free side."""
    kind: str = F("plane", "plane | sphere | cylinder (vertical axis)",
                  choices=("plane", "sphere", "cylinder"))
    point_ned_m: tuple[float, ...] = F((1.0, 0.0, 0.0), "plane: a point on the plane, NED m",
                                       length=3)
    normal_ned: tuple[float, ...] = F((-1.0, 0.0, 0.0),
                                      "plane: normal toward the free side, NED (normalised on load)",
                                      length=3)
    center_ned_m: tuple[float, ...] = F((2.0, 0.0, -1.0),
                                        "sphere: centre; cylinder: a point on the axis, NED m",
                                        length=3)
    radius_m: float = F(0.5, "sphere / cylinder radius, m (>= 0.01: MIN_RADIUS_M)",
                        lo=MIN_RADIUS_M)
    stiffness_n_m: float = F(3000.0, "contact stiffness K_e, N/m", lo=0.0, lo_open=True)
    damping_n_s_m: float = F(20.0, "contact damping, N s/m (the normal force never pulls)", lo=0.0)
    friction_coefficient: float = F(0.2, "Coulomb friction coefficient mu (0 = frictionless, "
                                         "the paper's case)", lo=0.0, hi=2.0)
    stick_velocity_m_s: float = F(0.01, "regularised stick zone of Coulomb friction: below this "
                                        "slip speed friction grows linearly, m/s",
                                  lo=0.0, lo_open=True)


@dataclass(frozen=True)
class Ground:
    """[ground]: the ground plane D = 0 and the landing gear's contact with it."""
    stiffness_n_m: float = F(3000.0, "stiffness per landing-gear foot, N/m", lo=0.0, lo_open=True)
    damping_n_s_m: float = F(60.0, "damping per foot, N s/m", lo=0.0)
    friction_coefficient: float = F(0.8, "Coulomb friction of the feet", lo=0.0, hi=2.0)
    stick_velocity_m_s: float = F(0.01, "regularised stick zone of the feet's Coulomb friction: "
                                        "below this slip speed friction grows linearly, m/s",
                                  lo=0.0, lo_open=True)
    hard_landing_speed_m_s: float = F(2.0, "touch-down speed above which a landing is a "
                                           "collision event, m/s", lo=0.0, lo_open=True)


@dataclass(frozen=True)
class Sensors:
    """[sensors]: seeded sensor models. Noise values are standard deviations per sample."""
    seed: int = F(1, "seed of every random stream in the plant (overridden by --seed)", lo=0)
    gyro_noise_rad_s: float = F(0.002, "IMU gyro noise, rad/s", lo=0.0)
    accel_noise_m_s2: float = F(0.02, "IMU accelerometer (specific force) noise, m/s^2", lo=0.0)
    position_noise_m: float = F(0.0, "state estimate position noise, m", lo=0.0)
    velocity_noise_m_s: float = F(0.0, "state estimate velocity noise, m/s", lo=0.0)
    attitude_noise_rad: float = F(0.0, "state estimate attitude noise (small rotation), rad",
                                  lo=0.0)
    rate_noise_rad_s: float = F(0.0, "state estimate body-rate noise, rad/s", lo=0.0)
    force_noise_n: float = F(0.05, "tool force/torque sensor force noise, N", lo=0.0)
    torque_noise_nm: float = F(0.005, "tool sensor torque noise, N m", lo=0.0)
    force_bias_n: tuple[float, ...] = F((0.0, 0.0, 0.0), "constant force bias in the sensor frame "
                                                         "(body FRD), N", length=3)
    force_delay_s: float = F(0.0, "delay of the force/torque sensor, s", lo=0.0, hi=1.0)
    force_sensor: bool = F(True, "the plant runs the F/T sensor as its own MAVLink device (own "
                                 "UDP port, compid 158, TOOL_WRENCH); false: no sensor on the "
                                 "wire (the offboard then refuses to fly, exit 1)")
    force_sensor_rate_hz: float = F(0.0, "TOOL_WRENCH rate of the F/T sensor device, Hz (0 = one "
                                         "sample per control period, i.e. the ODOMETRY rate the "
                                         "offboard gets)", lo=0.0, hi=10000.0)


COM_OBL_RC_ACT = {"position": 0, "return": 3, "land": 4, "hold": 5}
"""[plant] failsafe_action -> PX4's COM_OBL_RC_ACT (commander/commander_params.c: 0 Position,
1 Altitude, 2 Manual, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm): the plant's parameter
and the offboard's check of a real PX4 read this one table."""


@dataclass(frozen=True)
class Plant:
    """[plant]: the simulated flight controller and integrator."""
    physics_rate_hz: int = F(1000, "fixed integration step rate (RK4), Hz", lo=100, hi=20000)
    control_rate_hz: int = F(250, "control period of a PlantCore built on its own (tests), Hz; "
                                  "divides physics_rate_hz. The MAVLink plant's period follows "
                                  "the ODOMETRY interval its API link streams (PX4 ONBOARD "
                                  "default 30 Hz, else what the offboard asks for: "
                                  "[controller] telemetry_rate_hz)", lo=10, hi=2000)
    ekf_rate_hz: float = F(100.0, "estimator output rate (1 / EKF2_PREDICT_US): ODOMETRY is "
                                  "never streamed faster, Hz", lo=1.0, hi=20000.0)
    start: str = F("ground", "ground: landed and disarmed; hover: airborne at start_position",
                   choices=("ground", "hover"))
    start_position_ned_m: tuple[float, ...] = F((0.0, 0.0, 0.0), "start position of the centre of "
                                                "mass, NED m (z is ignored for start = ground)",
                                                length=3)
    start_yaw_rad: float = F(0.0, "start heading, rad", lo=-math.pi, hi=math.pi)
    failsafe_action: str = F("position", "what offboard loss does (PX4's COM_OBL_RC_ACT): "
                                         "position (PX4's default 0: without RC it falls back "
                                         "to Return) | return | land | hold",
                             choices=("position", "return", "land", "hold"))
    offboard_loss_timeout_s: float = F(1.0, "COM_OF_LOSS_T: no setpoint this long in OFFBOARD "
                                            "(simulated time) triggers the failsafe, s",
                                       lo=0.0, lo_open=True)
    rate_controller: str = F("px4", "px4: stock PX4's rate loop, allocation and motor output "
                                      "([px4]); paper: THEORY 9 (corrected eq. 18), a custom "
                                      "module no stock PX4 has; pid: a plain rate PID in N m",
                             choices=("px4", "paper", "pid"))
    rate_beta_1_s: float = F(40.0, "beta of the corrected (18), 1/s", lo=0.0, lo_open=True)
    rate_pid_p: tuple[float, ...] = F((0.15, 0.15, 0.2), "rate PID proportional gain, "
                                      "N m / (rad/s)", lo=0.0, length=3)
    rate_pid_i: tuple[float, ...] = F((0.2, 0.2, 0.1), "rate PID integral gain, N m / rad",
                                      lo=0.0, length=3)
    rate_pid_d: tuple[float, ...] = F((0.003, 0.003, 0.0), "rate PID derivative gain, "
                                      "N m / (rad/s^2)", lo=0.0, length=3)
    land_speed_m_s: float = F(0.7, "descent speed in Land, m/s", lo=0.0, lo_open=True)
    lockstep_timeout_s: float = F(1.0, "lockstep: wall-clock wait for a setpoint before falling "
                                       "back to real time, s", lo=0.0, lo_open=True)


@dataclass(frozen=True)
class Controller:
    """[controller]: the offboard hybrid force/motion controller (docs/THEORY.md 3-8)."""
    tangential_k: float = F(4.0, "k of (13), N per unit of q", lo=0.0, lo_open=True)
    tangential_b: float = F(4.0, "b of (13), N s per unit of q", lo=0.0, lo_open=True)
    tangential_ki: float = F(0.0, "k_i of (13), our addition: an integral of the surface-"
                                  "coordinate error, N per unit of q per s (0 = the paper's "
                                  "(13)); takes out a steady force bias, e.g. an autopilot "
                                  "estimate's tilt error, that k alone turns into an offset",
                             lo=0.0)
    tangential_integral_limit_n: float = F(0.5, "anti-windup: |k_i I_q| per coordinate is held "
                                                "below this, N", lo=0.0, lo_open=True)
    approach_kp: float = F(6.0, "k_p of (14), N/m", lo=0.0, lo_open=True)
    approach_kv: float = F(5.0, "k_v of (14), N s/m", lo=0.0, lo_open=True)
    approach_h_star_m: float = F(-0.01, "h* of (14): target slightly inside the surface, m",
                                 hi=0.0)
    force_ki_1_s: float = F(1.5, "k_i of (15), 1/s (needs force_b > mass * k_i)",
                            lo=0.0, lo_open=True)
    force_b_n_s_m: float = F(8.0, "b of (15), N s/m", lo=0.0, lo_open=True)
    force_integral_limit_n: float = F(10.0, "anti-windup: |k_i I_f| is held below this, N",
                                      lo=0.0, lo_open=True)
    force_desired_n: float = F(6.0, "f_d: push into the surface, N (> 0, THEORY 3.4)",
                               lo=0.0, lo_open=True)
    force_ramp_time_s: float = F(1.0, "f_d rises from 0 to force_desired_n over this time after "
                                      "the switch to (15), s (0 = step)", lo=0.0)
    contact_on_n: float = F(0.5, "switch (14) -> (15) when f_h exceeds this ...", lo=0.0,
                            lo_open=True)
    contact_debounce_s: float = F(0.02, "... for this long, s", lo=0.0)
    contact_off_n: float = F(0.2, "switch back to (14) when f_h falls below this ...", lo=0.0)
    contact_off_debounce_s: float = F(0.05, "... for this long, s", lo=0.0)
    force_stale_s: float = F(0.1, "a force sample older than this is no contact information, s",
                             lo=0.0, lo_open=True)
    nu3_mode: str = F("yaw", "free direction nu3: zero (nu3 -> 0) | yaw (hold heading) | "
                             "stabilize (the nu3-action (26))",
                      choices=("zero", "yaw", "stabilize"))
    nu3_eps: float = F(2.0, "epsilon of (26); <= 1 fails (THEORY 8)", lo=0.0, lo_open=True)
    nu3_kappa_1_s: float = F(10.0, "gain driving nu3 to its reference, 1/s", lo=0.0, lo_open=True)
    yaw_kp_1_s: float = F(2.0, "heading gain for nu3_mode = yaw, 1/s", lo=0.0, lo_open=True)
    yaw_follows_contact: bool = F(True, "nu3_mode = yaw: where holding the planned heading in "
                                        "the push needs more than the rotors give, the heading "
                                        "faces the surface normal at the tip, or turns the tool "
                                        "along the measured contact force (normal + friction): "
                                        "mission.feasibility.push_heading_mode; false: always "
                                        "held")
    internal_damping_1_s: float = F(0.0, "damping injected into the internal dynamics (nu1, nu2) "
                                         "through u_d in the hybrid phases, 1/s (0 = the paper's "
                                         "laws; an addition, offboard.control.internal_damping)",
                                    lo=0.0)
    internal_damping_v_crit_rad_s: float = F(
        0.0, "0: internal_damping_1_s as set; > 0: scaled up for tools whose planar escape "
             "threshold v_crit of (27) (THEORY 8) is below this, by (this / v_crit)^2 "
             "(mission.feasibility.internal_damping_for_tool), rad/s", lo=0.0)
    telemetry_rate_hz: float = F(100.0, "ODOMETRY rate the offboard asks for "
                                        "(SET_MESSAGE_INTERVAL); its control period is the "
                                        "measured ODOMETRY interval, Hz", lo=1.0, hi=10000.0)
    latency_compensation: bool = F(True, "predict each telemetry sample forward over the "
                                         "setpoint latency measured with TIMESYNC (0 on a perfect "
                                         "lockstep link: nothing then changes; offboard.predictor)")
    rate_beta_1_s: float = F(25.0, "through a PX4 rate loop ([plant] rate_controller = px4): "
                                    "the rate-tracking gain beta of THEORY 9, applied by the "
                                    "offboard (docs/px4_control.md), 1/s", lo=0.0, lo_open=True)
    rate_integral_1_s2: float = F(0.0, "through a PX4 rate loop: integral gain on the rate error "
                                       "(docs/px4_control.md), 1/s^2", lo=0.0)
    position_kp_1_s2: float = F(3.0, "free-flight (take-off, go-to, retreat, land) position gain, "
                                     "1/s^2", lo=0.0, lo_open=True)
    position_kd_1_s: float = F(3.0, "free-flight velocity gain, 1/s", lo=0.0, lo_open=True)
    attitude_gain_1_s: float = F(8.0, "free-flight attitude gain, 1/s", lo=0.0, lo_open=True)
    max_rate_rad_s: float = F(15.0, "monitor: abort when |omega| exceeds this, rad/s",
                              lo=0.0, lo_open=True)
    max_tilt_deg: float = F(45.0, "monitor: abort when the tilt exceeds this, deg (45 = PX4's "
                                  "MPC_TILTMAX_AIR; the Hold after an escape recovers from 45 deg, "
                                  "not from 70: mission/paper/ keeps 70, docs/paper.md)",
                            lo=0.0, lo_open=True, hi=180.0)
    max_nu_rad_s: float = F(15.0, "monitor: abort when |(nu1, nu2)| exceeds this, rad/s",
                            lo=0.0, lo_open=True)


@dataclass(frozen=True)
class Task:
    """[task]: the phases the offboard flies and their targets."""
    phases: tuple[str, ...] = F(("takeoff", "goto", "approach", "force", "retreat", "land"),
                                "the phases in order (a sub-sequence of the default list)")
    takeoff_altitude_m: float = F(1.0, "take-off height of the centre of mass above ground, m",
                                  lo=0.0, lo_open=True)
    start_tip_ned_m: tuple[float, ...] = F((0.7, 0.0, -1.3), "where the tool tip waits before the "
                                           "approach, NED m (on the free side)", length=3)
    goto_duration_s: float = F(4.0, "time to fly to the start pose and settle, s",
                               lo=0.0, lo_open=True)
    approach_timeout_s: float = F(8.0, "the approach must reach contact within this, s",
                                  lo=0.0, lo_open=True)
    force_duration_s: float = F(12.0, "time in the force phase (push and track), s",
                                lo=0.0, lo_open=True)
    trajectory: str = F("sine", "q_d(t) on the surface: hold | line | sine | circle | waypoints",
                        choices=("hold", "line", "sine", "circle", "waypoints"))
    trajectory_amplitude_q: tuple[float, ...] = F((0.3, 0.0), "line: total offset; sine: amplitude "
                                                  "per axis; circle: radius in [0]; in surface "
                                                  "coordinates (plane m, m; sphere rad, rad; "
                                                  "cylinder rad, m)", length=2)
    trajectory_period_s: float = F(15.7, "sine / circle period; line duration, s",
                                   lo=0.0, lo_open=True)
    trajectory_waypoints_q: tuple[tuple[float, ...], ...] = F((), "waypoints: offsets [q1, q2] "
                                                              "from the contact point, reached at "
                                                              "equal intervals over the phase")
    retreat_distance_m: float = F(0.3, "retreat along the surface normal, m", lo=0.0, lo_open=True)
    retreat_duration_s: float = F(3.0, "time for the retreat, s", lo=0.0, lo_open=True)
    land_timeout_s: float = F(15.0, "landing must finish within this, s", lo=0.0, lo_open=True)


@dataclass(frozen=True)
class Link:
    """[link]: seeded faults injected on the plant <-> offboard link (both directions)."""
    loss_fraction: float = F(0.0, "probability a datagram is dropped", lo=0.0, hi=1.0)
    latency_s: float = F(0.0, "added one-way latency, s", lo=0.0, hi=1.0)
    jitter_s: float = F(0.0, "uniform extra latency in [0, jitter], s", lo=0.0, hi=1.0)
    duplicate_fraction: float = F(0.0, "probability a datagram is sent twice", lo=0.0, hi=1.0)
    reorder_fraction: float = F(0.0, "probability a datagram swaps with the next", lo=0.0, hi=1.0)
    seed: int = F(7, "seed of the fault stream", lo=0)
    signing_key_file: str = F("", "path of a 32-byte MAVLink 2 signing key shared by plant and "
                                  "offboard (empty = no signing); relative to the mission file")


@dataclass(frozen=True)
class Origin:
    """[origin]: the geodetic position of the local NED origin (the plant's GPS, global position
    and home; mission.geo maps NED <-> latitude / longitude as PX4 does). Default: PX4 SITL's
    default home (PX4_HOME_LAT / _LON / _ALT)."""
    lat_deg: float = F(47.397742, "latitude of NED (0, 0, 0), degrees (WGS-84)", lo=-90.0,
                       hi=90.0)
    lon_deg: float = F(8.545594, "longitude of NED (0, 0, 0), degrees (WGS-84)", lo=-180.0,
                       hi=180.0)
    alt_amsl_m: float = F(488.0, "altitude of NED (0, 0, 0) above mean sea level, m",
                          lo=-1000.0, hi=10000.0)


@dataclass(frozen=True)
class Px4:
    """[px4]: stock PX4 parameters of the plant's autopilot (rate_controller = "px4"), by PX4's
    names and in PX4's units; the defaults are PX4's own except where the doc says this airframe
    was tuned (docs/px4.md: the PX4 tuning guide applied to [vehicle]). The offboard reads the
    same values over PARAM_REQUEST_READ."""
    MC_ROLLRATE_P: float = F(0.75, "roll rate P, normalised torque per rad/s (tuned; PX4 0.15)", lo=0.0)
    MC_ROLLRATE_I: float = F(0.5, "roll rate I, normalised torque per rad (tuned; PX4 0.2)", lo=0.0)
    MC_ROLLRATE_D: float = F(0.0033, "roll rate D, normalised torque per rad/s^2 (tuned; PX4 0.003)", lo=0.0)
    MC_ROLLRATE_FF: float = F(0.0, "roll rate feed-forward, normalised torque per rad/s", lo=0.0)
    MC_ROLLRATE_K: float = F(1.0, "roll rate controller gain K (P, I, D are multiplied by it)",
                             lo=0.0, lo_open=True)
    MC_PITCHRATE_P: float = F(0.75, "pitch rate P, normalised torque per rad/s (tuned; PX4 0.15)", lo=0.0)
    MC_PITCHRATE_I: float = F(0.5, "pitch rate I, normalised torque per rad (tuned; PX4 0.2)", lo=0.0)
    MC_PITCHRATE_D: float = F(0.0033, "pitch rate D, normalised torque per rad/s^2 (tuned; PX4 0.003)", lo=0.0)
    MC_PITCHRATE_FF: float = F(0.0, "pitch rate feed-forward, normalised torque per rad/s",
                               lo=0.0)
    MC_PITCHRATE_K: float = F(1.0, "pitch rate controller gain K", lo=0.0, lo_open=True)
    MC_YAWRATE_P: float = F(0.67, "yaw rate P, normalised torque per rad/s (tuned; PX4 0.2)", lo=0.0)
    MC_YAWRATE_I: float = F(0.25, "yaw rate I, normalised torque per rad (tuned; PX4 0.1)", lo=0.0)
    MC_YAWRATE_D: float = F(0.0, "yaw rate D, normalised torque per rad/s^2", lo=0.0)
    MC_YAWRATE_FF: float = F(0.0, "yaw rate feed-forward, normalised torque per rad/s", lo=0.0)
    MC_YAWRATE_K: float = F(1.0, "yaw rate controller gain K", lo=0.0, lo_open=True)
    MC_RR_INT_LIM: float = F(0.3, "roll rate integrator limit, normalised torque", lo=0.0)
    MC_PR_INT_LIM: float = F(0.3, "pitch rate integrator limit, normalised torque", lo=0.0)
    MC_YR_INT_LIM: float = F(0.3, "yaw rate integrator limit, normalised torque", lo=0.0)
    MC_YAW_TQ_CUTOFF: float = F(0.0, "low-pass cutoff of the yaw torque setpoint, Hz (0 = off; PX4 2, which makes this airframe's yaw overshoot 24 %)",
                                lo=0.0)
    MC_AIRMODE: int = F(0, "0 disabled, 1 roll/pitch, 2 roll/pitch/yaw", lo=0, hi=2)
    IMU_GYRO_CUTOFF: float = F(40.0, "gyro low-pass (2nd-order Butterworth) cutoff, Hz "
                                     "(0 = off)", lo=0.0)
    IMU_DGYRO_CUTOFF: float = F(20.0, "angular-acceleration (D term) low-pass cutoff, Hz "
                                      "(0 = off)", lo=0.0)
    IMU_GYRO_RATEMAX: int = F(500, "rate-loop rate, Hz; must divide [plant] physics_rate_hz "
                                   "(PX4's default 400 does not divide 1 kHz)", lo=50, hi=2000)
    THR_MDL_FAC: float = F(0.3, "thrust model factor: PX4 commands x with THR_MDL_FAC x^2 + "
                                "(1 - THR_MDL_FAC) x = the allocated thrust (PX4 default 0)",
                           lo=0.0, hi=1.0)
    MPC_THR_HOVER: float = F(0.40875, "normalised collective thrust at hover (PX4's thrust "
                                      "setpoint, the allocator's input); when the file does not "
                                      "set it, derived from [vehicle] mass_kg, max_thrust_n, "
                                      "motor_thrust_curve and THR_MDL_FAC (hover_thrust_norm); "
                                      "the offboard maps lambda through it", lo=0.05, hi=0.95)
    # PX4's multicopter position controller (mc_pos_control, sitl_plant.px4_mc): PX4's defaults
    MPC_XY_P: float = F(0.95, "horizontal position gain, (m/s) per m", lo=0.0, hi=2.0)
    MPC_Z_P: float = F(1.0, "vertical position gain, (m/s) per m", lo=0.1, hi=1.5)
    MPC_XY_VEL_P_ACC: float = F(1.8, "horizontal velocity P, (m/s^2) per (m/s)", lo=1.2, hi=5.0)
    MPC_XY_VEL_I_ACC: float = F(0.4, "horizontal velocity I, (m/s^2) per m", lo=0.0, hi=60.0)
    MPC_XY_VEL_D_ACC: float = F(0.2, "horizontal velocity D, (m/s^2) per (m/s^2)", lo=0.0,
                                hi=2.0)
    MPC_Z_VEL_P_ACC: float = F(4.0, "vertical velocity P, (m/s^2) per (m/s)", lo=2.0, hi=15.0)
    MPC_Z_VEL_I_ACC: float = F(2.0, "vertical velocity I, (m/s^2) per m", lo=0.2, hi=3.0)
    MPC_Z_VEL_D_ACC: float = F(0.0, "vertical velocity D, (m/s^2) per (m/s^2)", lo=0.0, hi=2.0)
    MPC_XY_VEL_MAX: float = F(12.0, "horizontal velocity limit of every velocity-controlled "
                                    "mode, m/s", lo=0.0, hi=20.0)
    MPC_Z_VEL_MAX_UP: float = F(3.0, "ascent velocity limit, m/s", lo=0.5, hi=8.0)
    MPC_Z_VEL_MAX_DN: float = F(1.5, "descent velocity limit, m/s", lo=0.5, hi=4.0)
    MPC_TILTMAX_AIR: float = F(45.0, "tilt limit in the air, deg", lo=20.0, hi=89.0)
    MPC_TILTMAX_LND: float = F(12.0, "tilt limit during the take-off ramp, deg", lo=5.0, hi=89.0)
    MPC_THR_MIN: float = F(0.12, "minimum collective thrust in the air, normalised", lo=0.05,
                           hi=0.5)
    MPC_THR_MAX: float = F(1.0, "maximum collective thrust, normalised", lo=0.0, hi=1.0)
    MPC_THR_XY_MARG: float = F(0.3, "horizontal thrust kept when the vertical saturates, "
                                    "normalised", lo=0.0, hi=0.5)
    MPC_ACC_DECOUPLE: int = F(1, "1: the tilt ignores the vertical acceleration setpoint", lo=0,
                              hi=1)
    MPC_VELD_LP: float = F(5.0, "low-pass cutoff of the velocity derivative (D term), Hz",
                           lo=0.0, hi=10.0)
    MPC_TKO_RAMP_T: float = F(3.0, "take-off ramp: the climb-rate limit rises over this, s",
                              lo=0.0, hi=5.0)
    COM_SPOOLUP_TIME: float = F(1.0, "after arming, no take-off before this, s", lo=0.0, hi=5.0)
    # PX4's multicopter attitude controller (mc_att_control)
    MC_ROLL_P: float = F(4.0, "roll attitude gain, (rad/s) per rad (PX4 main's default)",
                         lo=0.0, hi=12.0)
    MC_PITCH_P: float = F(4.0, "pitch attitude gain, (rad/s) per rad (PX4 main's default)",
                          lo=0.0, hi=12.0)
    MC_YAW_P: float = F(2.8, "yaw attitude gain, (rad/s) per rad", lo=0.0, hi=5.0)
    MC_YAW_WEIGHT: float = F(0.4, "weight of yaw against roll/pitch in the attitude error",
                             lo=0.0, hi=1.0)
    MC_ROLLRATE_MAX: float = F(220.0, "roll rate limit of the attitude controller, deg/s",
                               lo=0.0, hi=1800.0)
    MC_PITCHRATE_MAX: float = F(220.0, "pitch rate limit of the attitude controller, deg/s",
                                lo=0.0, hi=1800.0)
    MC_YAWRATE_MAX: float = F(200.0, "yaw rate limit of the attitude controller, deg/s", lo=0.0,
                              hi=1800.0)


@dataclass(frozen=True)
class Simulator:
    """[simulator]: the plant as PX4's simulator (`aerotool plant --autopilot px4`: PX4's
    simulator_mavlink module connects over TCP; docs/px4.md "The plant as PX4's simulator").
    Noise values are standard deviations per sample; the defaults of the GPS, magnetometer and
    barometer are those of PX4's own simulated sensors (sensor_gps_sim, sensor_mag_sim,
    sensor_baro_sim), the IMU's aerotool's (a MEMS IMU of the ADIS16448 class)."""
    imu_rate_hz: int = F(250, "HIL_SENSOR (accelerometer, gyroscope) rate = the lockstep rate, "
                              "Hz (PX4 SITL's 250); divides [plant] physics_rate_hz",
                         lo=50, hi=2000)
    mag_rate_hz: int = F(50, "magnetometer fields of HIL_SENSOR, Hz; divides imu_rate_hz",
                         lo=1, hi=2000)
    baro_rate_hz: int = F(50, "barometer fields of HIL_SENSOR, Hz; divides imu_rate_hz",
                          lo=1, hi=2000)
    gps_rate_hz: int = F(10, "HIL_GPS rate, Hz; divides imu_rate_hz", lo=1, hi=50)
    state_rate_hz: int = F(50, "HIL_STATE_QUATERNION (ground truth) rate, Hz; divides "
                               "imu_rate_hz", lo=1, hi=2000)
    noise: bool = F(True, "the noise and bias models below; false: every value sent is the "
                          "truth (GPS still reports gps_eph_m / gps_epv_m)")
    gyro_noise_rad_s: float = F(0.005, "gyroscope white noise, rad/s", lo=0.0, hi=10.0)
    gyro_bias_walk_rad_s: float = F(4e-5, "gyroscope bias random walk, rad/s per sqrt(s) (the "
                                          "bias starts at 0)", lo=0.0, hi=1.0)
    accel_noise_m_s2: float = F(0.05, "accelerometer white noise, m/s^2", lo=0.0, hi=100.0)
    accel_bias_walk_m_s2: float = F(0.002, "accelerometer bias random walk, m/s^2 per sqrt(s)",
                                    lo=0.0, hi=10.0)
    mag_noise_gauss: float = F(0.02, "magnetometer white noise, gauss (PX4 sensor_mag_sim: "
                                     "0.02, 0.02, 0.03)", lo=0.0, hi=1.0)
    baro_noise_pa: float = F(1.0, "barometer white noise, Pa (PX4 sensor_baro_sim)", lo=0.0,
                             hi=1000.0)
    gps_position_noise_m: float = F(0.2, "GPS horizontal position white noise per axis, m "
                                         "(PX4 sensor_gps_sim)", lo=0.0, hi=100.0)
    gps_altitude_noise_m: float = F(0.5, "GPS altitude white noise, m (PX4 sensor_gps_sim)",
                                    lo=0.0, hi=100.0)
    gps_velocity_noise_m_s: float = F(0.07, "GPS velocity white noise per axis, m/s (PX4 "
                                            "sensor_gps_sim: 0.06, 0.077, 0.158)",
                                      lo=0.0, hi=10.0)
    gps_eph_m: float = F(0.9, "horizontal accuracy HIL_GPS reports, m (PX4 sensor_gps_sim)",
                         lo=0.01, hi=100.0)
    gps_epv_m: float = F(1.78, "vertical accuracy HIL_GPS reports, m (PX4 sensor_gps_sim)",
                         lo=0.01, hi=100.0)
    gps_satellites: int = F(16, "satellites HIL_GPS reports (PX4 needs EKF2_REQ_NSATS, 6)",
                            lo=0, hi=255)
    mocap_rate_hz: int = F(0, "motion capture: ODOMETRY (position and attitude in the mission's "
                              "NED frame, MAV_FRAME_LOCAL_NED) to PX4 over the simulator link at "
                              "this rate, Hz, as a lab's mocap system feeds PX4's EKF2 external "
                              "vision; divides imu_rate_hz; 0 = off (GPS only). On, `aerotool fly "
                              "--autopilot px4` sets EKF2 to fuse it instead of GPS (docs/px4.md) "
                              "and refuses a rate EKF2's vision buffer cannot hold when EKF2 "
                              "trails PX4's clock (above 50 Hz at a 500 Hz IMU: aerotool.ekf2_ev)",
                           lo=0, hi=2000)
    offboard_sync: bool = F(True, "lockstep: hold PX4's clock until the offboard has answered "
                                  "the ODOMETRY it is due (aerotool offboard --sim-sync reports "
                                  "each answered sample on the F/T sensor link), so the "
                                  "setpoint latency is fixed and runs repeat; a simulation "
                                  "device with no counterpart on a vehicle. Off: the offboard "
                                  "runs free beside a lockstep PX4")
    offboard_sync_timeout_s: float = F(0.1, "offboard_sync: wall-clock wait for an answer "
                                             "before PX4's clock moves on without it, s",
                                       lo=0.001, hi=60.0)
    mocap_position_noise_m: float = F(0.0005, "mocap position white noise per axis, m (a "
                                              "marker-based system: well under 1 mm)",
                                      lo=0.0, hi=1.0)
    mocap_attitude_noise_rad: float = F(0.001, "mocap attitude white noise per axis (a small "
                                               "rotation), rad", lo=0.0, hi=1.0)
    mag_field: str = F("px4_wmm", "px4_wmm: the field PX4's World Magnetic Model tables give at "
                                  "[origin] (mission/magnetic.py); fixed: the three mag_* keys "
                                  "below", choices=("px4_wmm", "fixed"))
    mag_declination_deg: float = F(3.4, "mag_field = fixed: declination, deg (+ east)",
                                   lo=-180.0, hi=180.0)
    mag_inclination_deg: float = F(63.2, "mag_field = fixed: inclination, deg (+ down)",
                                   lo=-90.0, hi=90.0)
    mag_strength_gauss: float = F(0.482, "mag_field = fixed: strength, gauss", lo=0.01, hi=1.0)
    connect_timeout_s: float = F(60.0, "wall-clock wait for PX4 to connect (TCP 4560 + "
                                       "instance) before the plant gives up, exit 1, s",
                                 lo=0.1, hi=3600.0)
    reply_timeout_s: float = F(5.0, "lockstep: wall-clock wait for the HIL_ACTUATOR_CONTROLS "
                                    "answering a HIL_SENSOR before PX4 counts as silent (one line, "
                                    "exit 1), s", lo=0.01, hi=600.0)
    lockstep_resync_s: float = F(0.5, "lockstep: wall-clock wait for PX4's answer after which "
                                      "the plant steps once without it (PX4 skipped a cycle: "
                                      "its clock would stop with the plant's), s; the silence "
                                      "limit stays reply_timeout_s", lo=0.001, hi=600.0)
    reply_timeout_sim_s: float = F(2.0, "simulated time without a HIL_ACTUATOR_CONTROLS (after "
                                        "the first) before PX4 counts as silent: real time, and "
                                        "lockstep when PX4 answers without the lockstep flag, s",
                                   lo=0.01, hi=600.0)


@dataclass(frozen=True)
class Run:
    """[run]: limits of one run."""
    max_duration_s: float = F(90.0, "simulated time after which the run is ended, s",
                              lo=0.0, lo_open=True)
    time_limit_ends_run: bool = F(False, "the run is meant to end on max_duration_s (a soak or "
                                         "timing run, benchmarks/soak.py): a phase plan longer "
                                         "than it is then a warning, not a refusal")
    collision_aborts: bool = F(True, "a collision the plant reports (body sphere or arm end on "
                                     "the surface or the ground, a hard landing) aborts the "
                                     "mission into the failsafe (exit 1); false: it is only "
                                     "logged and the mission goes on")


_SECTIONS: dict[str, type] = {
    "mission": Meta, "vehicle": Vehicle, "tool": Tool, "surface": Surface, "ground": Ground,
    "sensors": Sensors, "plant": Plant, "controller": Controller, "task": Task, "link": Link,
    "origin": Origin, "px4": Px4, "simulator": Simulator, "run": Run,
}
_ATTR = {"mission": "meta"}
HOVER_KEY = "px4.MPC_THR_HOVER"
"""The derived key (Mission.derived): the hover throttle, from the vehicle when not set."""
TASK_PHASES = ("takeoff", "goto", "approach", "force", "retreat", "land")


@dataclass(frozen=True)
class Mission:
    """A whole mission. `text` is the exact TOML flown; `path` where it came from (may be '')."""
    meta: Meta = field(default_factory=Meta)
    vehicle: Vehicle = field(default_factory=Vehicle)
    tool: Tool = field(default_factory=Tool)
    surface: Surface = field(default_factory=Surface)
    ground: Ground = field(default_factory=Ground)
    sensors: Sensors = field(default_factory=Sensors)
    plant: Plant = field(default_factory=Plant)
    controller: Controller = field(default_factory=Controller)
    task: Task = field(default_factory=Task)
    link: Link = field(default_factory=Link)
    origin: Origin = field(default_factory=Origin)
    px4: Px4 = field(default_factory=Px4)
    simulator: Simulator = field(default_factory=Simulator)
    run: Run = field(default_factory=Run)
    text: str = ""
    path: str = ""
    derived: tuple[str, ...] = (HOVER_KEY,)
    """Keys the file did not set whose value is computed from others ("px4.MPC_THR_HOVER":
    `hover_thrust_norm`); `replace` computes them again."""

    def replace(self, section: str, **changes: Any) -> "Mission":
        """A copy with some fields of one section changed (validated like a file). A derived key
        (`derived`) follows the keys it comes from, unless it is set here."""
        attr = _ATTR.get(section, section)
        sec = dataclasses.replace(getattr(self, attr), **changes)
        m = dataclasses.replace(self, **{attr: sec})
        if section == "px4" and "MPC_THR_HOVER" in changes:
            m = dataclasses.replace(m, derived=tuple(k for k in m.derived if k != HOVER_KEY))
        elif HOVER_KEY in m.derived:
            m = _derive_hover(m, self.path or "<mission>")
        _check_cross(m, self.path or "<mission>")
        return m


def hover_thrust_norm(mass_kg: float, max_thrust_n: float, motor_curve: float,
                      thr_mdl_fac: float) -> float:
    """PX4's MPC_THR_HOVER for this vehicle: the normalised collective thrust setpoint u_h that
    hovers. PX4's allocator spreads u over the motors; FunctionMotors::updateValues
    (src/lib/mixer_module/functions/FunctionMotors.hpp) commands x with THR_MDL_FAC x^2 +
    (1 - THR_MDL_FAC) x = u, and the motors give max_thrust_n / 4 (a x^2 + (1 - a) x), a =
    motor_thrust_curve. Hover: a x^2 + (1 - a) x = m g / max_thrust_n, so
    u_h = f x^2 + (1 - f) x at that x (= m g / max_thrust_n when THR_MDL_FAC matches the motors;
    mission.airframe.thrust_curve_inverse / thrust_curve are the same two curves).
    Can exceed 1 (the vehicle cannot hover); the feasibility pass refuses that."""
    c = mass_kg * G_M_S2 / max_thrust_n
    a = motor_curve
    if a > 1.1920929e-07 and c > 0.0:
        x = (-(1.0 - a) + math.sqrt((1.0 - a) ** 2 + 4.0 * a * c)) / (2.0 * a)
    else:
        x = c
    return thr_mdl_fac * x * x + (1.0 - thr_mdl_fac) * x


def _derive_hover(m: "Mission", src: str) -> "Mission":
    """m with [px4] MPC_THR_HOVER = hover_thrust_norm of its vehicle, held inside the key's
    bounds (a vehicle outside them is the feasibility pass's to refuse: hover vs max thrust)."""
    v, p = m.vehicle, m.px4
    meta = {f.name: f.metadata for f in dataclasses.fields(Px4)}["MPC_THR_HOVER"]
    h = hover_thrust_norm(v.mass_kg, v.max_thrust_n, v.motor_thrust_curve, p.THR_MDL_FAC)
    h = min(max(h, meta["lo"]), meta["hi"])
    return dataclasses.replace(m, px4=dataclasses.replace(p, MPC_THR_HOVER=h))


def mission_fields() -> dict[str, list[tuple[str, Any, str]]]:
    """section -> [(key, default, doc)], for documentation and generated tests."""
    out = {}
    for name, cls in _SECTIONS.items():
        out[name] = [(f.name, f.default, f.metadata["doc"]) for f in dataclasses.fields(cls)]
    return out


def _fmt(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


def _number(where: str, v: Any, *, integer: bool) -> float | int:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        kind = "an integer" if integer else "a number"
        raise MissionError(f"{where}: expected {kind}, got {_fmt(v)}")
    if integer and not isinstance(v, int):
        raise MissionError(f"{where}: expected an integer, got {_fmt(v)}")
    if integer:
        if not -MAX_INTEGER <= v <= MAX_INTEGER:
            raise MissionError(f"{where}: expected an integer with |n| <= {MAX_INTEGER}, "
                               f"got {_fmt(v)}")
        return v
    if not math.isfinite(v):
        raise MissionError(f"{where}: expected a finite number, got {_fmt(v)}")
    if not -MAX_ABS_NUMBER <= v <= MAX_ABS_NUMBER:
        raise MissionError(f"{where}: expected a number with |x| <= {MAX_ABS_NUMBER:g}, "
                           f"got {_fmt(v)}")
    return float(v)


def _check_name(where: str, v: str) -> None:
    """[mission] name names the log file: one plain file-name part (MAX_NAME_CHARS)."""
    if not v:
        raise MissionError(f"{where}: expected a non-empty name, got ''")
    if len(v) > MAX_NAME_CHARS:
        raise MissionError(f"{where}: expected at most {MAX_NAME_CHARS} characters (it names "
                           f"the log file), got {len(v)}")
    if "/" in v or "\\" in v:
        raise MissionError(f"{where}: expected a name without path separators (it names the "
                           f"log file inside logs/), got {_fmt(v)}")
    if v.startswith("."):
        raise MissionError(f"{where}: expected a name not starting with '.' (it names the log "
                           f"file inside logs/; no '..'), got {_fmt(v)}")
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in v):
        raise MissionError(f"{where}: expected a name without control characters, got {_fmt(v)}")


def _check_range(where: str, v: float, meta: dict) -> None:
    lo, hi = meta["lo"], meta["hi"]
    bad = ((lo is not None and (v < lo or (meta["lo_open"] and v == lo)))
           or (hi is not None and (v > hi or (meta["hi_open"] and v == hi))))
    if bad:
        parts = []
        if lo is not None:
            parts.append(("> " if meta["lo_open"] else ">= ") + f"{lo:g}")
        if hi is not None:
            parts.append(("< " if meta["hi_open"] else "<= ") + f"{hi:g}")
        raise MissionError(f"{where}: expected a value {' and '.join(parts)}, got {_fmt(v)}")


def _convert(where: str, f: dataclasses.Field, v: Any) -> Any:
    meta = f.metadata
    default = f.default
    if isinstance(default, bool):
        if not isinstance(v, bool):
            raise MissionError(f"{where}: expected true or false, got {_fmt(v)}")
        return v
    if isinstance(default, int):
        n = _number(where, v, integer=True)
        _check_range(where, n, meta)
        return n
    if isinstance(default, float):
        x = _number(where, v, integer=False)
        _check_range(where, x, meta)
        return x
    if isinstance(default, str):
        if not isinstance(v, str):
            raise MissionError(f"{where}: expected a string, got {_fmt(v)}")
        if len(v) > MAX_STRING_CHARS:
            raise MissionError(f"{where}: expected at most {MAX_STRING_CHARS} characters, got "
                               f"{len(v)}")
        if f.name == "name":
            _check_name(where, v)
        if meta["choices"] and v not in meta["choices"]:
            raise MissionError(f"{where}: expected one of {', '.join(meta['choices'])}, "
                               f"got {v!r}")
        return v
    if isinstance(default, tuple):
        if not isinstance(v, list):
            raise MissionError(f"{where}: expected a list, got {_fmt(v)}")
        if len(v) > MAX_LIST_ITEMS:
            raise MissionError(f"{where}: expected at most {MAX_LIST_ITEMS} items, got {len(v)}")
        if f.name == "phases":
            for p in v:
                if p not in TASK_PHASES:
                    raise MissionError(f"{where}: expected phases from {', '.join(TASK_PHASES)}, "
                                       f"got {p!r}")
            order = [TASK_PHASES.index(p) for p in v]
            if order != sorted(set(order)):
                raise MissionError(f"{where}: expected phases in the order "
                                   f"{', '.join(TASK_PHASES)} without repeats, got {v}")
            return tuple(v)
        if f.name == "trajectory_waypoints_q":
            pts = []
            for p in v:
                if not isinstance(p, list) or len(p) != 2:
                    raise MissionError(f"{where}: expected a list of [q1, q2] pairs, got {_fmt(p)}")
                pts.append(tuple(_number(where, c, integer=False) for c in p))
            return tuple(pts)
        n = meta["length"]
        if n is not None and len(v) != n:
            raise MissionError(f"{where}: expected a list of {n} numbers, got {len(v)} items")
        out = []
        for c in v:
            x = _number(where, c, integer=False)
            _check_range(where, x, meta)
            out.append(x)
        return tuple(out)
    raise AssertionError(f"unhandled field type for {where}")  # a bug, not a user error


def tool_offset_error(d) -> str | None:
    """What is wrong with a tool offset d (body FRD, m), or None: |d3| >= MIN_D3_M (d3 != 0 for
    decoding (17), and far enough from it: MIN_D3_M's doc), |d| <= MAX_TOOL_M."""
    d = [float(x) for x in d]
    if abs(d[2]) < MIN_D3_M:
        return (f"expected |d3| >= {MIN_D3_M:g} m (d3 != 0: decoding (17) divides by it; the internal "
                f"dynamics' fast mode sqrt(g/|d3|) must stay within the control loop's reach), "
                f"got {d}")
    if math.sqrt(sum(x * x for x in d)) > MAX_TOOL_M:
        return f"expected |d| <= {MAX_TOOL_M:g} m (a rigid tool on the vehicle), got {d}"
    return None


def seed_error(seed: int) -> str | None:
    """What is wrong with a seed given on a command line (--seed), or None: the mission file's
    rule for [sensors] seed, 0 <= seed <= MAX_INTEGER (2^31 - 1)."""
    if not 0 <= seed <= MAX_INTEGER:
        return (f"--seed: expected an integer 0..{MAX_INTEGER} (2^31 - 1, as [sensors] seed in a "
                f"mission file), got {seed}")
    return None


def _check_cross(m: Mission, src: str) -> None:
    """Rules that involve several fields."""
    p, c, s, t = m.plant, m.controller, m.surface, m.tool
    if p.physics_rate_hz % p.control_rate_hz:
        raise MissionError(f"{src}: [plant] control_rate_hz: expected a divisor of "
                           f"physics_rate_hz = {p.physics_rate_hz}, got {p.control_rate_hz}")
    if c.force_b_n_s_m <= m.vehicle.mass_kg * c.force_ki_1_s:
        raise MissionError(f"{src}: [controller] force_b_n_s_m: expected > mass_kg * force_ki_1_s "
                           f"= {m.vehicle.mass_kg * c.force_ki_1_s:g} (otherwise (15) is unstable, "
                           f"THEORY 3.4), got {c.force_b_n_s_m:g}")
    if c.contact_off_n >= c.contact_on_n:
        raise MissionError(f"{src}: [controller] contact_off_n: expected < contact_on_n = "
                           f"{c.contact_on_n:g} (hysteresis), got {c.contact_off_n:g}")
    err = tool_offset_error(t.tip_offset_frd_m)
    if err:
        raise MissionError(f"{src}: [tool] tip_offset_frd_m: {err}")
    if s.kind == "plane" and math.hypot(*s.normal_ned) < 1e-9:
        raise MissionError(f"{src}: [surface] normal_ned: expected a non-zero vector, got "
                           f"{list(s.normal_ned)}")
    if m.task.trajectory == "waypoints" and not m.task.trajectory_waypoints_q:
        raise MissionError(f"{src}: [task] trajectory_waypoints_q: expected at least one [q1, q2] "
                           f"waypoint for trajectory = \"waypoints\", got none")
    sim = m.simulator
    if p.physics_rate_hz % sim.imu_rate_hz:
        raise MissionError(f"{src}: [simulator] imu_rate_hz: expected a divisor of [plant] "
                           f"physics_rate_hz = {p.physics_rate_hz}, got {sim.imu_rate_hz}")
    for key in ("mag_rate_hz", "baro_rate_hz", "gps_rate_hz", "state_rate_hz",
                "mocap_rate_hz"):
        v = getattr(sim, key)
        if key == "mocap_rate_hz" and v == 0:
            continue
        if v > sim.imu_rate_hz or sim.imu_rate_hz % v:
            raise MissionError(f"{src}: [simulator] {key}: expected a divisor of imu_rate_hz = "
                               f"{sim.imu_rate_hz}, got {v}")
    if p.start == "hover" and p.start_position_ned_m[2] >= -m.vehicle.landing_gear_height_m:
        raise MissionError(f"{src}: [plant] start_position_ned_m: expected z < "
                           f"-{m.vehicle.landing_gear_height_m:g} (above ground, NED) for start = "
                           f"\"hover\", got {p.start_position_ned_m[2]:g}")


def parse_mission(text: str, source: str = "<mission>") -> Mission:
    """Parse and validate mission TOML text. `source` names the file in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise MissionError(f"{source}: not valid TOML: {e}") from None
    sections = {}
    for name, value in data.items():
        if name not in _SECTIONS:
            raise MissionError(f"{source}: unknown section [{name}]: expected one of "
                               f"{', '.join('[' + s + ']' for s in _SECTIONS)}")
        if not isinstance(value, dict):
            raise MissionError(f"{source}: {name}: expected a [{name}] table, got {_fmt(value)}")
        cls = _SECTIONS[name]
        fields = {f.name: f for f in dataclasses.fields(cls)}
        kwargs = {}
        for key, v in value.items():
            where = f"{source}: [{name}] {key}"
            if key not in fields:
                close = [k for k in fields if k.split("_")[0] == key.split("_")[0]]
                hint = f" (did you mean {close[0]}?)" if close else ""
                raise MissionError(f"{where}: unknown key{hint}; expected one of "
                                   f"{', '.join(fields)}")
            kwargs[key] = _convert(where, fields[key], v)
        if name == "surface" and "normal_ned" in kwargs:
            nv = kwargs["normal_ned"]
            norm = math.sqrt(sum(c * c for c in nv))
            if norm < 1e-9:
                raise MissionError(f"{source}: [surface] normal_ned: expected a non-zero vector, "
                                   f"got {list(nv)}")
            kwargs["normal_ned"] = tuple(c / norm for c in nv)
        sections[_ATTR.get(name, name)] = cls(**kwargs)
    hover_set = "MPC_THR_HOVER" in data.get("px4", {})
    m = Mission(**sections, text=text, path=source, derived=() if hover_set else (HOVER_KEY,))
    if not hover_set:
        m = _derive_hover(m, source)
    _check_cross(m, source)
    return m


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; every problem is a one-line `MissionError`."""
    p = Path(path)
    try:
        size = p.stat().st_size if p.is_file() else 0
        if size > MAX_MISSION_FILE_BYTES:
            raise MissionError(f"{p}: expected a mission file of at most "
                               f"{MAX_MISSION_FILE_BYTES} bytes, got {size}")
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError(f"{p}: mission file not found") from None
    except IsADirectoryError:
        raise MissionError(f"{p}: expected a mission file, got a directory") from None
    except (OSError, UnicodeDecodeError) as e:
        raise MissionError(f"{p}: cannot read the mission file: {e}") from None
    return parse_mission(text, str(path))


def field_mission_path() -> Path:
    """mission/field.toml: PX4 SITL's open field (`aerotool plant` without a mission)."""
    return Path(__file__).resolve().parent / "field.toml"


def default_mission_path() -> Path:
    """The default mission, mission/wall.toml."""
    return Path(__file__).resolve().parent / "wall.toml"
