"""The autopilot replica held to PX4's own numbers: golden-vector conformance (issue 23).

Golden files (format: the README beside them, e.g. ../shared/px4_golden/README.md) hold outputs
of PX4's own C++ for random inputs. `check_dir` runs every row through the functions the plant
flies with (sitl_plant.px4: setup, gyro_sample, rate_control, allocate, motor_commands,
rate_step; sitl_plant.px4_mc: setup, attitude_rates) and compares each `out_*` value: a value
passes if |err| <= 1e-6 or |err| <= 1e-4 |golden| (NaN only against NaN). A row passes if all
its values do. A failing row is counted in a named class only by a rule stated here (CLASSES)
and tested (tests/sitl_plant/test_px4_conformance.py), never skipped; every other failing row fails.

`read_dir` reads and validates the files (GoldenFormatError: one line naming the file, line and
column); the rest is pure. benchmarks/px4_golden.py is the command line, docs/px4_control.md
"Golden-vector conformance" the description.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import itertools
import json
import math
from pathlib import Path

import numpy as np

from aerotool.mission import airframe as AF
from aerotool.mission.model import Mission

from aerotool.sitl_plant import px4 as X4
from aerotool.sitl_plant import px4_mc as MC

__all__ = ["TOL_ABS", "TOL_REL", "CLASSES", "FILES", "GoldenFormatError", "value_passes",
           "read_dir", "check_file", "check_dir"]

TOL_ABS = 1e-6
TOL_REL = 1e-4
"""The golden README's tolerance: |err| <= TOL_ABS or |err| <= TOL_REL |golden|."""

NEAR_180 = "near_180_float32"
SAT_FLAG = "saturation_flag_float32"
ALLOC_RESIDUE = "allocation_residue_float32"
ALLOC_NOISE_ULPS = 16
CLASSES = {
    NEAR_180: "attitude_control.csv, case_kind 3 or 4 (the README's near-180 degree cases) only: "
              "the row passes when one float32 quantity at a near-180 degree decision point of "
              "AttitudeControl::update is taken another way (px4_mc.ATT_ROUNDING_VARIANTS: the "
              "delta-yaw cosine or sine up to ATT_ROUNDING_ULPS ulps up or down before acosf / "
              "asinf, or the sign canonical() picks for the delta yaw or the error quaternion)",
    ALLOC_RESIDUE: "allocation.csv and rate_loop_chain.csv: every failing value is an allocated "
                   "actuator setpoint out_u* within ALLOC_NOISE_ULPS FLT_EPSILON M of PX4's, M "
                   "the largest magnitude of the row's torque and thrust inputs (float32 "
                   "cancellation in mix * control and desaturation leaves that much), or the "
                   "out_motor* of such an actuator, which is the replica's thrust model of "
                   "PX4's out_u* (sqrt near 0 magnifies the residue); all other values pass",
    SAT_FLAG: "rate_loop_chain.csv only: the row passes when saturation flags the rate "
              "controller holds are decided another way, each of those decisions within float32 "
              "rounding of its threshold when it was published (the axis' unallocated torque "
              "|u| < FLT_EPSILON + SAT_NOISE, or | |u|^2 - 1e-6 | < 2 |u| SAT_NOISE for "
              "torque_setpoint_achieved); the run goes on from the state with PX4's decision",
}
"""The named classes of rows that differ only by a float32 decision of PX4's, and their rules."""

SAT_NOISE = 64 * X4.FLT_EPSILON
"""The float32 rounding of an unallocated torque (setpoint - allocated, normalised, |.| <= ~1):
a few ulps of the operands; a flag decided by a value closer than this to its threshold is
rounding noise."""

_FLT_EPSILON = X4.FLT_EPSILON


class GoldenFormatError(ValueError):
    """A golden directory or file that cannot be read as the README's format."""


def value_passes(value: float, golden: float) -> bool:
    """The README's rule: |err| <= 1e-6 or |err| <= 1e-4 |golden|; NaN passes only against NaN."""
    if math.isnan(golden) or math.isnan(value):
        return math.isnan(golden) and math.isnan(value)
    if math.isinf(golden) or math.isinf(value):
        return value == golden
    err = abs(value - golden)
    return err <= TOL_ABS or err <= TOL_REL * abs(golden)


# ------------------------------------------------------------------------------ the files
_ROT = ("x", "y", "z")
_RATE_GAINS = [f"{g}_{a}" for g in ("kp", "ki", "kd", "ff", "int_lim") for a in _ROT]
FILES = {
    "rate_control.csv": (
        ["seq", "reset", *_RATE_GAINS, "yaw_tq_cutoff_hz", *[f"rate_{a}" for a in _ROT],
         *[f"rate_sp_{a}" for a in _ROT], *[f"ang_acc_{a}" for a in _ROT], "dt_s", "landed",
         *[f"sat_pos_{a}" for a in _ROT], *[f"sat_neg_{a}" for a in _ROT]],
        ["out_torque_x", "out_torque_y", "out_torque_z_unfiltered", "out_torque_z_filtered",
         "out_integ_x", "out_integ_y", "out_integ_z"]),
    "gyro_filters.csv": (
        ["seq", "reset", "sample_hz", "imu_gyro_cutoff_hz", "imu_dgyro_cutoff_hz",
         *[f"gyro_raw_{a}" for a in _ROT]],
        [*[f"out_rate_{a}" for a in _ROT], *[f"out_ang_acc_{a}" for a in _ROT]]),
    "allocation.csv": (
        ["airmode", "thr_mdl_fac", "arm_m", "km_m", "ct", "torque_roll", "torque_pitch",
         "torque_yaw", "thrust_up"],
        [*[f"out_u{i}" for i in range(4)], "out_unalloc_roll", "out_unalloc_pitch",
         "out_unalloc_yaw", "out_unalloc_thrust_up", *[f"out_motor{i}" for i in range(4)]]),
    "attitude_control.csv": (
        [*[f"q_{c}" for c in "wxyz"], *[f"qd_{c}" for c in "wxyz"], "yawspeed_ff_rad_s",
         "MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "MC_YAW_WEIGHT",
         *[f"rate_max_{a}_rad_s" for a in _ROT], "case_kind"],
        [f"out_rate_sp_{a}" for a in _ROT]),
    "rate_loop_chain.csv": (
        ["seq", "reset", *_RATE_GAINS, "yaw_tq_cutoff_hz", "airmode", "thr_mdl_fac", "arm_m",
         "km_m", "ct", "status_period_s", *[f"rate_{a}" for a in _ROT],
         *[f"rate_sp_{a}" for a in _ROT], *[f"ang_acc_{a}" for a in _ROT], "thrust", "dt_s",
         "landed"],
        ["out_torque_x", "out_torque_y", "out_torque_z_filtered",
         *[f"out_integ_{a}" for a in _ROT], *[f"out_u{i}" for i in range(4)],
         *[f"out_unalloc_{a}" for a in _ROT], *[f"out_motor{i}" for i in range(4)]]),
    "effectiveness.json": (["arm_m", "km_m", "ct"],
                           ["mix_roll_pitch_yaw_thrustup", "control_allocation_scale"]),
}
"""file -> (input columns, output columns): what each file must have (more columns are fine)."""


def _read_csv(path: Path, name: str) -> list[dict]:
    inputs, outputs = FILES[name]
    try:
        with open(path, newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if not header:
                raise GoldenFormatError(f"{path}: empty file, expected a CSV header")
            header = [h.strip() for h in header]
            missing = [c for c in inputs + outputs if c not in header]
            if missing:
                raise GoldenFormatError(f"{path}: missing column(s) {', '.join(missing)}")
            rows = []
            for line_no, rec in enumerate(reader, start=2):
                if not rec:
                    continue
                if len(rec) != len(header):
                    raise GoldenFormatError(f"{path}: line {line_no}: {len(rec)} fields, "
                                            f"expected {len(header)} (the header's)")
                row = {}
                for col, text in zip(header, rec):
                    try:
                        row[col] = float(text)
                    except ValueError:
                        raise GoldenFormatError(f"{path}: line {line_no}: column {col}: "
                                                f"expected a number, got {text!r}") from None
                row["_line"] = line_no
                rows.append(row)
    except UnicodeDecodeError:
        raise GoldenFormatError(f"{path}: not a text CSV file") from None
    except csv.Error as e:
        raise GoldenFormatError(f"{path}: not a CSV file ({e})") from None
    if not rows:
        raise GoldenFormatError(f"{path}: no data rows")
    return rows


def _read_effectiveness(path: Path) -> list[dict]:
    try:
        data = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise GoldenFormatError(f"{path}: not a JSON file ({e})") from None
    if not isinstance(data, dict) or not data:
        raise GoldenFormatError(f"{path}: expected an object of geometries")
    rows = []
    for geo, g in data.items():
        try:
            arm, km, ct = (float(g[k]) for k in ("arm_m", "km_m", "ct"))
            mix = np.array(g["mix_roll_pitch_yaw_thrustup"], dtype=float)
            scale = np.array(g["control_allocation_scale"], dtype=float)
        except (KeyError, TypeError, ValueError) as e:
            raise GoldenFormatError(f"{path}: geometry {geo!r}: expected arm_m, km_m, ct, "
                                    f"mix_roll_pitch_yaw_thrustup, control_allocation_scale "
                                    f"({type(e).__name__}: {e})") from None
        if mix.shape != (4, 4) or scale.shape != (6,):
            raise GoldenFormatError(f"{path}: geometry {geo!r}: expected a 4x4 mix and 6 scales, "
                                    f"got {mix.shape} and {scale.shape}")
        rows.append({"_line": geo, "arm_m": arm, "km_m": km, "ct": ct, "mix": mix,
                     "scale": scale})
    return rows


def read_dir(directory) -> dict[str, list[dict]]:
    """The golden files of `directory` that this check knows (FILES), read and validated:
    file name -> rows (dicts of floats, plus "_line"). GoldenFormatError for a missing
    directory, no known file, or a malformed one."""
    d = Path(directory)
    if not d.is_dir():
        raise GoldenFormatError(f"{d}: no such directory (expected the golden files, "
                                f"e.g. ../shared/px4_golden)")
    out = {}
    for name in FILES:
        p = d / name
        if not p.exists():
            continue
        out[name] = _read_effectiveness(p) if name.endswith(".json") else _read_csv(p, name)
    if not out:
        raise GoldenFormatError(f"{d}: none of the golden files {', '.join(FILES)}")
    return out


# ------------------------------------------------------------------------------ the replica
_BASE = Mission()


def _mission(r: dict, vehicle: bool = False, **px4) -> Mission:
    """The default mission with the row's PX4 parameters (and rotors) in place (no validation:
    a golden row may use values a mission file would refuse)."""
    if any(k in r for k in ("kp_x", "kp_y")):
        for i, a in enumerate(("ROLLRATE", "PITCHRATE", "YAWRATE")):
            ax = _ROT[i]
            px4.update({f"MC_{a}_K": 1.0, f"MC_{a}_P": r[f"kp_{ax}"], f"MC_{a}_I": r[f"ki_{ax}"],
                        f"MC_{a}_D": r[f"kd_{ax}"], f"MC_{a}_FF": r[f"ff_{ax}"]})
        px4.update({"MC_RR_INT_LIM": r["int_lim_x"], "MC_PR_INT_LIM": r["int_lim_y"],
                    "MC_YR_INT_LIM": r["int_lim_z"], "MC_YAW_TQ_CUTOFF": r["yaw_tq_cutoff_hz"]})
    m = dataclasses.replace(_BASE, px4=dataclasses.replace(_BASE.px4, **px4))
    if vehicle:
        m = dataclasses.replace(m, vehicle=dataclasses.replace(
            m.vehicle, arm_radius_m=r["arm_m"], rotor_km_m=r["km_m"], max_thrust_n=4.0 * r["ct"]))
    return m


def _result():
    return {"rows": 0, "passed": 0, "failed": 0, "classified": {}, "worst_abs": 0.0,
            "worst_row": None, "worst_column": None, "failed_rows": [], "classified_rows": {}}


def _compare(values, r, outputs):
    """(all pass, worst |err|, its column) of one row."""
    ok = True
    worst, wcol = 0.0, None
    for col, v in zip(outputs, values):
        g = r[col]
        if not value_passes(v, g):
            ok = False
        e = abs(v - g) if not (math.isnan(v) or math.isnan(g)) else (
            0.0 if math.isnan(v) and math.isnan(g) else math.inf)
        if wcol is None or e > worst:
            worst, wcol = e, col
    return ok, worst, wcol


def _tally(res, i, r, ok, worst, wcol, cls=None):
    res["rows"] += 1
    if ok:
        res["passed"] += 1
    elif cls is not None:
        res["classified"][cls] = res["classified"].get(cls, 0) + 1
        res["classified_rows"].setdefault(cls, []).append(i)
        return
    else:
        res["failed"] += 1
        res["failed_rows"].append(i)
    if res["worst_row"] is None or worst > res["worst_abs"]:
        res["worst_abs"], res["worst_row"], res["worst_column"] = worst, i, wcol


def _rate_control_file(rows):
    outputs = FILES["rate_control.csv"][1]
    res = _result()
    X = Q = None
    for i, r in enumerate(rows):
        if X is None or r["reset"] == 1.0:
            X = X4.new_state()[0]
        Q = X4.setup(_mission(r), 1000)[0]
        for k, a in enumerate(_ROT):
            X.sat_pos[k] = r[f"sat_pos_{a}"]
            X.sat_neg[k] = r[f"sat_neg_{a}"]
            X.rate_f[k] = r[f"rate_{a}"]
            X.accel_f[k] = r[f"ang_acc_{a}"]
            X.rate_sp[k] = r[f"rate_sp_{a}"]
        X4.rate_control(X, Q, r["landed"], r["dt_s"])
        vals = (X.torque_n[0], X.torque_n[1], X.torque_n[2], X.yaw_tq_f,
                X.integ[0], X.integ[1], X.integ[2])
        _tally(res, i, r, *_compare(vals, r, outputs))
    return res


def _gyro_file(rows):
    outputs = FILES["gyro_filters.csv"][1]
    res = _result()
    X = Q = None
    for i, r in enumerate(rows):
        if X is None or r["reset"] == 1.0:
            m = _mission(r, IMU_GYRO_CUTOFF=r["imu_gyro_cutoff_hz"],
                         IMU_DGYRO_CUTOFF=r["imu_dgyro_cutoff_hz"])
            Q = X4.setup(m, r["sample_hz"])[0]
            X = X4.new_state()[0]
        X4.gyro_sample(X, Q, r["gyro_raw_x"], r["gyro_raw_y"], r["gyro_raw_z"])
        vals = (*X.rate_f, *X.accel_f)
        _tally(res, i, r, *_compare(vals, r, outputs))
    return res


def _alloc_outputs(X, Q, thrust_up):
    X4.motor_commands(X, Q)
    return (*X.u, *X.unalloc,
            thrust_up - X4.allocated_thrust(X, Q), *(2.0 * x - 1.0 for x in X.x))


def alloc_residue_rule(vals, r, outputs, inputs, thr_mdl_fac) -> bool:
    """ALLOC_RESIDUE: every failing value is an out_u* within ALLOC_NOISE_ULPS FLT_EPSILON M of
    PX4's (M = max(1, |inputs|)), or the out_motor* of such an actuator whose PX4 value is the
    replica's thrust model (FunctionMotors, THR_MDL_FAC) of PX4's out_u* (sqrt near 0 magnifies
    the residue); `vals` the replica's outputs in `outputs` order."""
    m = max([1.0] + [abs(r[c]) for c in inputs])
    bound = ALLOC_NOISE_ULPS * _FLT_EPSILON * m
    got = dict(zip(outputs, vals))
    failing = [c for c in outputs if not value_passes(got[c], r[c])]

    def residue(i):
        c = f"out_u{i}"
        return abs(got[c] - r[c]) <= bound

    def explained(c):
        if c.startswith("out_u") and c[5:].isdigit():
            return residue(int(c[5:]))
        if c.startswith("out_motor") and c[9:].isdigit():
            i = int(c[9:])
            mine = 2.0 * X4.thrust_curve_inverse(r[f"out_u{i}"], thr_mdl_fac) - 1.0
            return residue(i) and value_passes(mine, r[c])
        return False

    return bool(failing) and all(explained(c) for c in failing)


_ALLOC_INPUTS = ("torque_roll", "torque_pitch", "torque_yaw", "thrust_up")
_CHAIN_INPUTS = ("out_torque_x", "out_torque_y", "out_torque_z_filtered", "thrust")


def _allocation_file(rows):
    outputs = FILES["allocation.csv"][1]
    res = _result()
    for i, r in enumerate(rows):
        m = _mission(r, vehicle=True, MC_AIRMODE=int(r["airmode"]), THR_MDL_FAC=r["thr_mdl_fac"])
        Q = X4.setup(m, 1000)[0]
        X = X4.new_state()[0]
        X4.allocate(X, Q, r["torque_roll"], r["torque_pitch"], r["torque_yaw"], r["thrust_up"])
        vals = _alloc_outputs(X, Q, r["thrust_up"])
        ok, worst, wcol = _compare(vals, r, outputs)
        cls = ALLOC_RESIDUE if (not ok and alloc_residue_rule(
            vals, r, outputs, _ALLOC_INPUTS, r["thr_mdl_fac"])) else None
        _tally(res, i, r, ok, worst, wcol, cls)
    return res


def _attitude_mp(r):
    m = _mission(r, MC_ROLL_P=r["MC_ROLL_P"], MC_PITCH_P=r["MC_PITCH_P"], MC_YAW_P=r["MC_YAW_P"],
                 MC_YAW_WEIGHT=r["MC_YAW_WEIGHT"],
                 MC_ROLLRATE_MAX=math.degrees(r["rate_max_x_rad_s"]),
                 MC_PITCHRATE_MAX=math.degrees(r["rate_max_y_rad_s"]),
                 MC_YAWRATE_MAX=math.degrees(r["rate_max_z_rad_s"]))
    MP = MC.setup(m.px4)[0]
    MP.rate_max[:] = [float(r[f"rate_max_{a}_rad_s"]) for a in _ROT]
    return MP


def _attitude_args(r):
    return (*[r[f"q_{c}"] for c in "wxyz"], *[r[f"qd_{c}"] for c in "wxyz"],
            r["yawspeed_ff_rad_s"])


def near_180_rule(MP, r) -> bool:
    """NEAR_180: a case_kind 3 / 4 row that passes with one of the rounding variants."""
    if r["case_kind"] not in (3.0, 4.0):
        return False
    outputs = FILES["attitude_control.csv"][1]
    args = _attitude_args(r)
    for v in range(1, MC.ATT_ROUNDING_VARIANTS + 1):
        if _compare(MC.attitude_rates(MP, *args, v), r, outputs)[0]:
            return True
    return False


def _attitude_file(rows):
    outputs = FILES["attitude_control.csv"][1]
    res = _result()
    for i, r in enumerate(rows):
        MP = _attitude_mp(r)
        ok, worst, wcol = _compare(MC.attitude_rates(MP, *_attitude_args(r), 0), r, outputs)
        cls = NEAR_180 if (not ok and near_180_rule(MP, r)) else None
        _tally(res, i, r, ok, worst, wcol, cls)
    return res


def _chain_setup(r):
    m = _mission(r, vehicle=True, MC_AIRMODE=int(r["airmode"]), THR_MDL_FAC=r["thr_mdl_fac"])
    Q = X4.setup(m, 1000)[0]
    Q.ca_period_us = float(round(r["status_period_s"] * 1e6))
    return Q


def _chain_row(X, Q, r):
    for k, a in enumerate(_ROT):
        X.rate_f[k] = r[f"rate_{a}"]
        X.accel_f[k] = r[f"ang_acc_{a}"]
        X.rate_sp[k] = r[f"rate_sp_{a}"]
    X.thrust_sp = r["thrust"]
    X4.rate_step(X, Q, r["landed"], 1.0, r["dt_s"])
    return (X.torque_n[0], X.torque_n[1], X.yaw_tq_f,
            *X.integ, *X.u,
            *X.unalloc, *(2.0 * x - 1.0 for x in X.x))


def marginal_flag_alternatives(unalloc) -> list[tuple]:
    """The flag sets (pos, neg per axis) PX4 may have published instead of the replica's for the
    unallocated torque `unalloc` (SAT_FLAG's rule): the decisions within float32 rounding of
    their thresholds taken any other way, the others as the replica's: torque_setpoint_achieved
    when |u|^2 is that close to 1e-6; each axis whose |u| < FLT_EPSILON + SAT_NOISE off,
    positive or negative (the sign of rounding noise is PX4's)."""
    u = [float(x) for x in unalloc]
    n2 = sum(x * x for x in u)
    n = math.sqrt(n2)
    achieved = n2 < X4.TORQUE_ACHIEVED_SQ
    own = [(float(x > _FLT_EPSILON), float(x < -_FLT_EPSILON)) for x in u]
    noise = [k for k in range(3) if abs(u[k]) < _FLT_EPSILON + SAT_NOISE]
    choices = [[own[k]] if k not in noise else [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
               for k in range(3)]
    out = []
    ach_options = [achieved]
    if abs(n2 - X4.TORQUE_ACHIEVED_SQ) < 2.0 * n * SAT_NOISE:
        ach_options.append(not achieved)
    for ach in ach_options:
        if ach:
            out.append((0.0,) * 6)
            continue
        for c0, c1, c2 in itertools.product(*choices):
            out.append((c0[0], c1[0], c2[0], c0[1], c1[1], c2[1]))
    mine = (0.0,) * 6 if achieved else tuple([f[0] for f in own] + [f[1] for f in own])
    return [f for f in dict.fromkeys(out) if f != mine]


def _chain_file(rows):
    outputs = FILES["rate_loop_chain.csv"][1]
    res = _result()
    X = Q = None
    alternatives = []           # the marginal alternatives of the flags the controller holds
    for i, r in enumerate(rows):
        if X is None or r["reset"] == 1.0:
            Q = _chain_setup(r)
            XT = X4.new_state()
            X = XT[0]
            alternatives = []
        before = copy.deepcopy(XT)
        vals = _chain_row(X, Q, r)
        ok, worst, wcol = _compare(vals, r, outputs)
        cls = None
        if not ok and alloc_residue_rule(vals, r, outputs, _CHAIN_INPUTS, r["thr_mdl_fac"]):
            cls = ALLOC_RESIDUE
        elif not ok:
            for alt in alternatives:
                Xa = copy.deepcopy(before)[0]
                Xa.sat_pos[:] = alt[:3]
                Xa.sat_neg[:] = alt[3:]
                if _compare(_chain_row(Xa, Q, r), r, outputs)[0]:
                    X4.STATE.assign(X, Xa)
                    cls = SAT_FLAG
                    break
        if X.ca_age_us == 0.0:        # published this tick: the flags held from now on
            alternatives = marginal_flag_alternatives(X.unalloc)
        _tally(res, i, r, ok, worst, wcol, cls)
    return res


def _effectiveness_file(rows):
    res = _result()
    for r in rows:
        mix, eff_n, eff = AF.allocation_matrices(AF.quad_x_rotors(r["arm_m"], r["km_m"]), r["ct"])
        vals, gold = [], []       # the mix per motor: roll, pitch, yaw, thrust up
        for i_m in range(4):
            vals += [mix[i_m, AF.ROLL], mix[i_m, AF.PITCH], mix[i_m, AF.YAW],
                     mix[i_m, AF.THRUST]]
            gold += list(r["mix"][i_m])
        # control_allocation_scale (roll, pitch, yaw, thrust x, y, z): eff_n = eff * scale;
        # a quad's thrust x / y have no rotors: PX4 gives them the thrust z scale
        sc = [float(np.max(np.abs(eff_n[a])) / np.max(np.abs(eff[a])))
              for a in (AF.ROLL, AF.PITCH, AF.YAW, AF.THRUST)]
        vals += [sc[0], sc[1], sc[2], sc[3], sc[3], sc[3]]
        gold += list(r["scale"])
        cols = [f"mix[{j // 4}][{j % 4}]" for j in range(16)] + [
            f"control_allocation_scale[{j}]" for j in range(6)]
        row = dict(zip(cols, gold))
        _tally(res, r["_line"], r, *_compare(vals, row, cols))
    return res


_CHECKS = {"rate_control.csv": _rate_control_file, "gyro_filters.csv": _gyro_file,
           "allocation.csv": _allocation_file, "attitude_control.csv": _attitude_file,
           "rate_loop_chain.csv": _chain_file, "effectiveness.json": _effectiveness_file}


def check_file(name: str, rows: list[dict]) -> dict:
    """One golden file's rows through the replica: {"rows", "passed", "failed", "classified":
    {class: n}, "worst_abs" (over the rows not classified), "worst_row" (0-based data row, or
    the geometry), "worst_column", "failed_rows", "classified_rows"}."""
    return _CHECKS[name](rows)


def check_dir(directory) -> dict[str, dict]:
    """Every known golden file of `directory` (read_dir) -> check_file's result."""
    return {name: check_file(name, rows) for name, rows in read_dir(directory).items()}
