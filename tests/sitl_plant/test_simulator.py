"""The plant as PX4's simulator, pure parts: the field rules PX4's simulator_mavlink reads, the
atmosphere and the magnetic field PX4 expects, the motor model, the noise models, the airframe's
PX4 parameters, the [simulator] mission keys."""

import math

import numpy as np
import pytest

from aerotool.mission import airframe as AF
from aerotool.mission.magnetic import MagField, bilinear, field_ned_gauss, px4_wmm_field
from aerotool.mission.model import G_M_S2, MissionError, parse_mission
from aerotool.sitl_plant import px4 as X4
from aerotool.sitl_plant.simulator import fields as FL
from aerotool.sitl_plant.simulator.motors import motor_wrench, rotor_thrusts_n
from aerotool.sitl_plant.simulator.noise import SensorNoise
from aerotool.sitl_plant.simulator.world import World, accel_ned_m_s2, body_from_ned

WALL = parse_mission("")


# ---------------------------------------------------------------- fields_updated and HIL_SENSOR
def test_fields_updated_bits_are_pxs_sensor_source_enum():
    # SimulatorMavlink.hpp: ACCEL 0b111, GYRO 0b111000, MAG 0b111000000, BARO 0b1101000000000
    assert (FL.ACCEL_BITS, FL.GYRO_BITS, FL.MAG_BITS, FL.BARO_BITS, FL.DIFF_PRESS_BITS) == \
        (7, 56, 448, 6656, 1024)
    imu_only = FL.fields_updated(False, False)
    assert imu_only == 63
    both = FL.fields_updated(True, True)
    # PX4 takes a sensor only when all of its bits are set
    for bits, want in ((imu_only, (True, True, False, False)), (both, (True, True, True, True)),
                       (FL.fields_updated(True, False), (True, True, True, False))):
        got = tuple((bits & b) == b for b in (FL.ACCEL_BITS, FL.GYRO_BITS, FL.MAG_BITS,
                                              FL.BARO_BITS))
        assert got == want
        assert bits & FL.DIFF_PRESS_BITS == 0        # no airspeed sensor on a multicopter


def test_hil_sensor_units():
    args = FL.hil_sensor(4000, (0.1, 0.2, -9.81), (0.01, 0.02, 0.03), (0.2, 0.01, 0.43),
                         95000.0, 11.8, 6719)
    from aerotool.wire import dialect
    msg = dialect.module().MAVLink_hil_sensor_message(*args)
    assert msg.time_usec == 4000 and msg.id == 0 and msg.fields_updated == 6719
    assert (msg.xacc, msg.yacc, msg.zacc) == (0.1, 0.2, -9.81)
    assert msg.abs_pressure == pytest.approx(950.0)       # hPa: PX4 multiplies by 100
    assert msg.pressure_alt == pytest.approx(FL.pressure_altitude_m(95000.0))
    assert msg.diff_pressure == 0.0


def test_hil_sensor_saturates_at_pxs_fifo_ranges():
    a = FL.hil_sensor(0, (200.0, -200.0, 1.0), (50.0, -50.0, 0.5), (0, 0, 0), 1e5, 15.0, 63)
    assert a[1:4] == (FL.ACCEL_RANGE_M_S2, -FL.ACCEL_RANGE_M_S2, 1.0)
    assert a[4:7] == (FL.GYRO_RANGE_RAD_S, -FL.GYRO_RANGE_RAD_S, 0.5)
    # the ranges fit PX4's int16 FIFO counts exactly
    assert round(FL.ACCEL_RANGE_M_S2 / (FL.ONE_G / 2048.0)) == 32767
    assert FL.ACCEL_RANGE_M_S2 == pytest.approx(16 * FL.ONE_G, rel=1e-4)
    assert math.degrees(FL.GYRO_RANGE_RAD_S) == pytest.approx(2000.0, rel=1e-4)


def test_isa_is_pxs_atmosphere():
    assert FL.isa_pressure_pa(0.0) == pytest.approx(101325.0)
    # the standard atmosphere at 1000 m: 89874.6 Pa
    assert FL.isa_pressure_pa(1000.0) == pytest.approx(89874.6, abs=2.0)
    for h in (-100.0, 0.0, 488.0, 3000.0):
        assert FL.pressure_altitude_m(FL.isa_pressure_pa(h)) == pytest.approx(h, abs=1e-6)
    assert FL.isa_temperature_c(488.0) == pytest.approx(15.0 - 6.5 * 0.488)
    # 1 m of altitude is about 11.5 Pa near 488 m: the baro resolves the vehicle's height
    assert FL.isa_pressure_pa(488.0) - FL.isa_pressure_pa(489.0) == pytest.approx(11.4, abs=0.3)


# ---------------------------------------------------------------- HIL_GPS, HIL_STATE_QUATERNION
def test_hil_gps_units_and_course():
    a = FL.hil_gps(100_000, 47.397742, 8.545594, 488.25, (0.0, 1.5, -0.2), 0.9, 1.78, 16)
    (t, fix, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, sats, gid, yaw) = a
    assert (t, fix, sats, gid, yaw) == (100_000, 3, 16, 0, 0)
    assert (lat, lon) == (473977420, 85455940)            # degE7
    assert alt == 488250                                  # mm AMSL
    assert (eph, epv) == (90, 178)                        # cm
    assert (vel, vn, ve, vd) == (150, 0, 150, -20)        # cm/s
    assert cog == 9000                                    # due east: 90.00 deg in cdeg
    assert FL.hil_gps(0, 0, 0, 0, (-1.0, -1e-9, 0), 1, 1, 10)[11] == 18000
    assert FL.hil_gps(0, 0, 0, 0, (0.0, 0.0, 1.0), 1, 1, 10)[11] == FL.COG_UNKNOWN


def test_hil_state_quaternion_units():
    a = FL.hil_state_quaternion(8000, (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3), 47.0, 8.0, 500.0,
                                (1.0, -2.0, 0.5), (0.0, 0.0, FL.ONE_G))
    assert a[1] == (1.0, 0.0, 0.0, 0.0) and a[2:5] == (0.1, 0.2, 0.3)
    assert a[7] == 500000 and a[8:11] == (100, -200, 50)
    assert a[11] == a[12] == round(math.sqrt(5.25) * 100)
    assert a[13:16] == (0, 0, 1000)                       # mG


# ---------------------------------------------------------------- HIL_ACTUATOR_CONTROLS
def test_actuator_command_rules():
    c = [0.5, 1.5, -0.2, float("nan")] + [0.0] * 12
    assert FL.actuator_command(c, 129, 1) == (True, True, (0.5, 1.0, 0.0, 0.0))
    assert FL.actuator_command(c, 1, 0) == (False, False, (0.0, 0.0, 0.0, 0.0))
    assert FL.actuator_command([0.3] * 16, 128, 0)[2] == (0.3,) * 4


# ---------------------------------------------------------------- motors
def test_hover_command_gives_the_weight():
    v = WALL.vehicle
    rotors = AF.rotors_of(v)
    u = AF.hover_thrust(v, WALL.px4.THR_MDL_FAC)
    assert u == pytest.approx(v.mass_kg * G_M_S2 / v.max_thrust_n, abs=1e-9)   # fac == curve
    x = AF.thrust_curve_inverse(u, WALL.px4.THR_MDL_FAC)     # what PX4 sends at hover
    thrust, tau = motor_wrench((x,) * 4, rotors, v.motor_thrust_curve)
    assert thrust == pytest.approx(v.mass_kg * G_M_S2, rel=1e-9)
    assert tau == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert motor_wrench((0.0,) * 4, rotors, v.motor_thrust_curve)[0] == 0.0
    assert motor_wrench((1.0,) * 4, rotors, v.motor_thrust_curve)[0] == \
        pytest.approx(v.max_thrust_n)


def test_motor_wrench_agrees_with_the_replicas_allocation_geometry():
    """The same rotors, the same signs as sitl_plant.px4.motor_wrench (the replica's motors)."""
    Q = X4.setup(WALL, WALL.plant.physics_rate_hz)[0]
    X = X4.new_state()[0]
    rotors = AF.rotors_of(WALL.vehicle)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = rng.uniform(0.0, 1.0, 4)
        X.x[:] = x
        want = X4.motor_wrench(X, Q)
        thrust, tau = motor_wrench(tuple(x), rotors, WALL.vehicle.motor_thrust_curve)
        assert (thrust, *tau) == pytest.approx(want, abs=1e-12)


def test_rotor_order_spin_and_torque_signs():
    rotors = AF.rotors_of(WALL.vehicle)
    # PX4 quad X (10016_none_iris, 4001_gz_x500): 0 front right CCW, 1 rear left CCW,
    # 2 front left CW, 3 rear right CW
    assert [(r.px_m > 0, r.py_m > 0, r.spin) for r in rotors] == [
        (True, True, "ccw"), (False, False, "ccw"), (True, False, "cw"), (False, True, "cw")]
    a = WALL.vehicle.motor_thrust_curve
    _, (tx, ty, tz) = motor_wrench((1.0, 0.0, 0.0, 0.0), rotors, a)
    assert tx < 0 and ty > 0 and tz > 0     # front-right rotor: rolls left, pitches up, CCW
    assert rotor_thrusts_n((2.0, -1.0, float("nan"), 0.5), rotors, a)[:3] == \
        (rotors[0].ct_n, 0.0, 0.0)


def test_px4_airframe_params():
    p = AF.px4_airframe_params(WALL)
    rotors = AF.rotors_of(WALL.vehicle)
    assert p["CA_AIRFRAME"] == 0 and p["CA_ROTOR_COUNT"] == 4
    for i, r in enumerate(rotors):
        assert (p[f"CA_ROTOR{i}_PX"], p[f"CA_ROTOR{i}_PY"], p[f"CA_ROTOR{i}_KM"],
                p[f"CA_ROTOR{i}_CT"]) == (r.px_m, r.py_m, r.km_m, r.ct_n)
        assert p[f"PWM_MAIN_FUNC{i + 1}"] == 101 + i
    assert p["THR_MDL_FAC"] == WALL.px4.THR_MDL_FAC
    assert p["MPC_THR_HOVER"] == pytest.approx(1.5 * 9.81 / 36.0, abs=1e-4)
    heavy = parse_mission("[vehicle]\nmass_kg = 2.0\n[px4]\nTHR_MDL_FAC = 0.0\n")
    hp = AF.px4_airframe_params(heavy)
    # PX4 without the thrust model: the linear command x = u must give m g through the curve
    x = hp["MPC_THR_HOVER"]
    assert 36.0 * AF.thrust_curve(x, 0.3) == pytest.approx(2.0 * 9.81, rel=1e-3)


# ---------------------------------------------------------------- the magnetic field
def test_field_at_zurich_is_pxs_table_value():
    # PX4's geo_magnetic_tables.hpp (main of 2026-03) interpolated at PX4 SITL's home:
    # declination 3.4056 deg, inclination 63.1572 deg, 48238.7 nT
    f = px4_wmm_field(47.397742, 8.545594)
    assert f.declination_deg == pytest.approx(3.4056, abs=0.003)
    assert f.inclination_deg == pytest.approx(63.1572, abs=0.002)
    assert f.strength_gauss == pytest.approx(0.482387, abs=2e-5)
    # a few of PX4's grid points (int16 table x scale): lat 40 lon 0 / 10, lat 50 lon 0 / 10
    for lat, lon, d_raw, i_raw, f_raw in ((40, 0, 252, 20340, 22117), (40, 10, 629, 20695, 22515),
                                          (50, 0, 193, 24176, 23819), (50, 10, 719, 24404, 24073)):
        g = px4_wmm_field(float(lat), float(lon))
        assert g.declination_deg == pytest.approx(d_raw * 0.00545143529, abs=0.003)
        assert g.inclination_deg == pytest.approx(i_raw * 0.00269892697, abs=0.0015)
        assert g.strength_gauss * 1e5 == pytest.approx(f_raw * 2.04183477, abs=1.1)


def test_bilinear_is_pxs_get_table_data():
    corner = lambda i, j: 100.0 * i + j                      # noqa: E731
    assert bilinear(-90.0, -180.0, corner) == 0.0
    assert bilinear(-85.0, -175.0, corner) == pytest.approx(50.0 + 0.5)
    assert bilinear(90.0, 180.0, corner) == pytest.approx(1800.0 + 36.0)   # clamped to the edge
    assert bilinear(0.0, 190.0, corner) == bilinear(0.0, -170.0, corner)   # wrapped


def test_field_vector_ned():
    n, e, d = field_ned_gauss(MagField(0.0, 60.0, 0.5))
    assert (n, e, d) == pytest.approx((0.25, 0.0, 0.5 * math.sqrt(3) / 2))
    n, e, d = field_ned_gauss(MagField(90.0, 0.0, 0.4))
    assert (n, e, d) == pytest.approx((0.0, 0.4, 0.0), abs=1e-12)


def test_world_frames_known_tilt_and_yaw():
    w = World(parse_mission('[simulator]\nmag_field = "fixed"\nmag_declination_deg = 0.0\n'
                            'mag_inclination_deg = 0.0\nmag_strength_gauss = 0.5\n'))
    assert w.mag_body_gauss((1, 0, 0, 0)) == pytest.approx((0.5, 0.0, 0.0))
    # yawed 90 deg right (nose east): north is to the vehicle's left (-y)
    h = math.sqrt(0.5)
    assert w.mag_body_gauss((h, 0, 0, h)) == pytest.approx((0.0, -0.5, 0.0), abs=1e-12)
    # gravity's specific force at rest (-g up) in a body rolled 30 deg right
    c, s = math.cos(math.radians(15)), math.sin(math.radians(15))
    q = (c, s, 0.0, 0.0)
    f = body_from_ned(q, (0.0, 0.0, -G_M_S2))
    assert f == pytest.approx((0.0, -G_M_S2 * 0.5, -G_M_S2 * math.cos(math.radians(30))))
    assert accel_ned_m_s2(q, f) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    assert w.pressure_pa((0, 0, -10.0)) == pytest.approx(FL.isa_pressure_pa(498.0))


# ---------------------------------------------------------------- noise
def test_noise_off_is_the_truth_and_on_is_seeded():
    off = SensorNoise(parse_mission("[simulator]\nnoise = false\n").simulator, 1)
    assert off.gyro((0.1, 0.2, 0.3), 0.004) == (0.1, 0.2, 0.3)
    assert off.accel((0.0, 0.0, -9.81), 0.004) == (0.0, 0.0, -9.81)
    assert off.baro(95000.0) == 95000.0
    assert off.gps((1.0, 2.0, -3.0), (0.1, 0.2, 0.3)) == ((1.0, 2.0, -3.0), (0.1, 0.2, 0.3))
    cfg = WALL.simulator
    a, b, c = SensorNoise(cfg, 5), SensorNoise(cfg, 5), SensorNoise(cfg, 6)
    xs = [a.gyro((0.0, 0.0, 0.0), 0.004) for _ in range(4000)]
    assert xs[:50] == [b.gyro((0.0, 0.0, 0.0), 0.004) for _ in range(50)]
    assert xs[0] != c.gyro((0.0, 0.0, 0.0), 0.004)
    std = float(np.std(np.array(xs)[:, 0]))
    assert 0.8 * cfg.gyro_noise_rad_s < std < 1.3 * cfg.gyro_noise_rad_s


def test_noise_channels_are_independent():
    cfg = WALL.simulator
    a, b = SensorNoise(cfg, 9), SensorNoise(cfg, 9)
    for _ in range(100):
        a.gyro((0.0, 0.0, 0.0), 0.004)
    assert a.baro(95000.0) == b.baro(95000.0)
    assert a.mag((0.2, 0.0, 0.4)) == b.mag((0.2, 0.0, 0.4))


# ---------------------------------------------------------------- the mission keys
@pytest.mark.parametrize("text, key", [
    ("[simulator]\nimu_rate_hz = 300\n", "imu_rate_hz"),
    ("[simulator]\ngps_rate_hz = 7\n", "gps_rate_hz"),
    ("[simulator]\nmag_rate_hz = 500\n", "mag_rate_hz"),
    ("[simulator]\nnoise = 1\n", "noise"),
    ("[simulator]\nmag_field = \"igrf\"\n", "mag_field"),
    ("[simulator]\nreply_timeout_s = 0\n", "reply_timeout_s"),
    ("[simulator]\ngyro_noise_rad_s = -1\n", "gyro_noise_rad_s"),
])
def test_bad_simulator_keys_are_one_line(text, key):
    with pytest.raises(MissionError) as e:
        parse_mission(text, "m.toml")
    msg = str(e.value)
    assert msg.startswith("m.toml: [simulator] " + key) and "\n" not in msg
