"""The replica against PX4's golden vectors (sitl_plant/px4_conformance.py, issue 23): the shared
golden set passes, each classification rule classifies what it names and nothing else, and the
command line reports bad input in one line."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from aerotool.sitl_plant import px4 as X4
from aerotool.sitl_plant import px4_conformance as C
from aerotool.sitl_plant import px4_mc as MC

ROOT = Path(__file__).resolve().parents[2]
GOLDEN = ROOT.parent / "shared" / "px4_golden"
SCRIPT = ROOT / "benchmarks" / "px4_golden.py"
needs_golden = pytest.mark.skipif(not GOLDEN.is_dir(), reason=f"no golden set at {GOLDEN}")


@needs_golden
def test_the_golden_set_passes_with_at_most_one_percent_classified():
    results = C.check_dir(GOLDEN)
    assert set(results) == set(C.FILES)
    for name, r in results.items():
        n_cls = sum(r["classified"].values())
        assert r["rows"] > 0 and r["failed"] == 0, (name, r["failed_rows"][:10])
        assert r["passed"] + n_cls == r["rows"]
        assert n_cls <= 0.01 * r["rows"], (name, r["classified"])
        assert set(r["classified"]) <= set(C.CLASSES)


@pytest.mark.flight
@needs_golden
def test_the_command_line_passes_on_the_golden_set_in_both_passes():
    p = subprocess.run([sys.executable, str(SCRIPT), str(GOLDEN), "--json"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    assert set(out) == set(C.FILES)
    for name, r in out.items():
        assert r["failed"] == 0 and r["interpreted"]["failed"] == 0
        assert r["interpreted"]["passed"] == r["passed"] and r["rows"] == r["interpreted"]["rows"]
        assert {"rows", "passed", "failed", "classified", "worst_abs"} <= set(r)


def test_value_rule_is_the_readmes():
    assert C.value_passes(1.0 + 0.9e-4, 1.0) and not C.value_passes(1.0 + 1.1e-4, 1.0)
    assert C.value_passes(0.9e-6, 0.0) and not C.value_passes(1.1e-6, 0.0)
    assert C.value_passes(math.nan, math.nan) and not C.value_passes(0.0, math.nan)
    assert not C.value_passes(math.nan, 0.0)


# ------------------------------------------------------------------ near_180_float32
def _attitude_row(q, qd, case_kind, golden):
    r = {"MC_ROLL_P": 6.5, "MC_PITCH_P": 6.5, "MC_YAW_P": 2.8, "MC_YAW_WEIGHT": 0.4,
         "rate_max_x_rad_s": 3.8, "rate_max_y_rad_s": 3.8, "rate_max_z_rad_s": 3.5,
         "yawspeed_ff_rad_s": math.nan, "case_kind": case_kind}
    r.update({f"q_{c}": v for c, v in zip("wxyz", q)})
    r.update({f"qd_{c}": v for c, v in zip("wxyz", qd)})
    r.update({f"out_rate_sp_{a}": v for a, v in zip("xyz", golden)})
    return r


def _near_180_pair():
    """A tilt plus a yaw error of 180 degrees: the delta-yaw sine is -1 up to rounding, where a
    few ulps move the output by far more than the tolerance."""
    h = 0.5 * 0.3
    q = (math.cos(h), math.sin(h), 0.0, 0.0)
    qd = (0.0, 0.0, math.sin(h), math.cos(h))          # yaw 180 deg, a pitch tilt
    r = _attitude_row(q, qd, 4.0, (0.0, 0.0, 0.0))
    MP = C._attitude_mp(r)
    mine = MC.attitude_rates(MP, *C._attitude_args(r), 0)
    for v in range(1, MC.ATT_ROUNDING_VARIANTS + 1):
        other = MC.attitude_rates(MP, *C._attitude_args(r), v)
        if not all(C.value_passes(a, b) for a, b in zip(mine, other)):
            return q, qd, mine, other
    raise AssertionError("no rounding variant changes this near-180 case")


def test_a_near_180_row_that_differs_by_a_float32_decision_is_classified():
    q, qd, mine, other = _near_180_pair()
    res = C.check_file("attitude_control.csv", [_attitude_row(q, qd, 4.0, other)])
    assert res["classified"] == {C.NEAR_180: 1} and res["failed"] == 0
    res = C.check_file("attitude_control.csv", [_attitude_row(q, qd, 4.0, mine)])
    assert res["passed"] == 1                           # PX4's own arithmetic: passes


def test_a_near_180_row_that_differs_otherwise_fails():
    q, qd, mine, other = _near_180_pair()
    off = tuple(x + 0.05 for x in mine)                 # not any rounding decision
    assert C.check_file("attitude_control.csv", [_attitude_row(q, qd, 4.0, off)])["failed"] == 1
    # the same float32 difference outside the README's near-180 cases is not classified
    assert C.check_file("attitude_control.csv", [_attitude_row(q, qd, 0.0, other)])["failed"] == 1


# ------------------------------------------------------------------ saturation_flag_float32
_GAINS = {**{f"kp_{a}": 0.15 for a in "xyz"}, **{f"ki_{a}": 2.0 for a in "xyz"},
          **{f"kd_{a}": 0.0 for a in "xyz"}, **{f"ff_{a}": 0.0 for a in "xyz"},
          **{f"int_lim_{a}": 0.3 for a in "xyz"}, "yaw_tq_cutoff_hz": 0.0}


def _chain_rows(n=4, force=None):
    """n rows of rate_loop_chain.csv whose outputs are the replica's own: roll saturated far
    (unallocated roll >> 0), pitch's unallocated torque 0 up to rounding, its rate error < 0.
    force = (tick, pos, neg): before that tick the held flags are set to pos / neg (what PX4's
    float32 published instead) and the run goes on from there."""
    base = {"seq": 0.0, **_GAINS, "airmode": 0.0, "thr_mdl_fac": 0.3, "arm_m": 0.2,
            "km_m": 0.05, "ct": 9.0, "status_period_s": 0.0, "rate_x": 0.0, "rate_y": 0.1,
            "rate_z": 0.0, "rate_sp_x": 5.0, "rate_sp_y": 0.0, "rate_sp_z": 0.0,
            "ang_acc_x": 0.0, "ang_acc_y": 0.0, "ang_acc_z": 0.0, "thrust": 0.5,
            "dt_s": 0.002, "landed": 0.0}
    outputs = C.FILES["rate_loop_chain.csv"][1]
    Q = C._chain_setup(base)
    X = X4.new_state()[0]
    rows = []
    for i in range(n):
        r = dict(base, reset=1.0 if i == 0 else 0.0)
        if force is not None and i == force[0]:
            X.sat_pos[:] = force[1]
            X.sat_neg[:] = force[2]
        r.update(zip(outputs, C._chain_row(X, Q, r)))
        rows.append(r)
    assert X.unalloc[0] > 0.01 and abs(X.unalloc[1]) < 1e-12
    return rows


def test_marginal_flag_alternatives_are_the_rounding_noise_ones():
    alts = C.marginal_flag_alternatives([0.4, 0.0, 1e-9])
    assert (1.0, 0.0, 0.0, 0.0, 1.0, 0.0) in alts             # pitch's noise taken negative
    assert (1.0, 1.0, 0.0, 0.0, 0.0, 0.0) in alts             # or positive
    assert (1.0, 0.0, 1.0, 0.0, 0.0, 0.0) in alts             # yaw 1e-9 < FLT_EPSILON: off
    assert all(a[0] == 1.0 for a in alts)                      # roll's 0.4 is no noise
    assert C.marginal_flag_alternatives([0.4, 0.01, -0.2]) == []
    # |u|^2 at 1e-6 within rounding: torque_setpoint_achieved either way
    assert (0.0,) * 6 in C.marginal_flag_alternatives([1e-3 * (1 + 1e-6), 0.0, 0.0])


def test_a_chain_row_that_differs_by_a_float32_flag_is_classified():
    neg_pitch = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    rows = _chain_rows(force=(2, neg_pitch[:3], neg_pitch[3:]))
    mine = C.check_file("rate_loop_chain.csv", _chain_rows())
    assert mine["passed"] == 4
    res = C.check_file("rate_loop_chain.csv", rows)
    assert res["classified"] == {C.SAT_FLAG: 1} and res["failed"] == 0
    assert res["classified_rows"][C.SAT_FLAG] == [2] and res["passed"] == 3


def test_a_chain_row_that_differs_otherwise_fails():
    # a flag on roll, whose unallocated torque is far from its threshold: no rounding
    rows = _chain_rows(force=(2, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)))
    res = C.check_file("rate_loop_chain.csv", rows)
    assert res["failed"] >= 1 and not res["classified"]
    rows = _chain_rows()
    rows[2]["out_integ_y"] += 1e-4                            # an integrator off by itself
    res = C.check_file("rate_loop_chain.csv", rows)
    assert res["failed"] == 1 and res["failed_rows"] == [2] and not res["classified"]


# ------------------------------------------------------------------ allocation_residue_float32
def _allocation_row(**kw):
    r = {"airmode": 0.0, "thr_mdl_fac": 0.3, "arm_m": 0.2, "km_m": 0.05, "ct": 9.0,
         "torque_roll": 3.0, "torque_pitch": 0.0, "torque_yaw": 0.0, "thrust_up": 0.5}
    r.update(kw)
    outputs = C.FILES["allocation.csv"][1]
    Q = X4.setup(C._mission(r, vehicle=True, MC_AIRMODE=0, THR_MDL_FAC=r["thr_mdl_fac"]), 1000)[0]
    X = X4.new_state()[0]
    X4.allocate(X, Q, r["torque_roll"], r["torque_pitch"], r["torque_yaw"], r["thrust_up"])
    r.update(zip(outputs, C._alloc_outputs(X, Q, r["thrust_up"])))
    return r


def test_an_allocation_residue_at_a_clipped_motor_is_classified():
    r = _allocation_row()
    zero = [i for i in range(4) if abs(r[f"out_u{i}"]) < 1e-12]
    assert zero                                              # roll 3: two motors at 0
    bound = C.ALLOC_NOISE_ULPS * X4.FLT_EPSILON * 3.0
    r[f"out_u{zero[0]}"] = 0.8 * bound                       # > 1e-6: fails the tolerance
    assert 0.8 * bound > C.TOL_ABS
    res = C.check_file("allocation.csv", [r])
    assert res["classified"] == {C.ALLOC_RESIDUE: 1}


def test_a_motor_output_that_differs_only_through_that_residue_is_classified():
    """THR_MDL_FAC 1: the motor command is sqrt(u), so a residue u ~ 1e-6 at a clipped motor
    is ~1e-3 at its output; PX4's output is the replica's thrust model of PX4's u."""
    r = _allocation_row(thr_mdl_fac=1.0)
    i = [k for k in range(4) if abs(r[f"out_u{k}"]) < 1e-12][0]
    u = 0.8 * C.ALLOC_NOISE_ULPS * X4.FLT_EPSILON * 3.0
    r[f"out_u{i}"] = u
    r[f"out_motor{i}"] = 2.0 * math.sqrt(u) - 1.0
    res = C.check_file("allocation.csv", [r])
    assert res["classified"] == {C.ALLOC_RESIDUE: 1}
    r[f"out_motor{i}"] += 1e-2                               # not the thrust model of PX4's u
    assert C.check_file("allocation.csv", [r])["failed"] == 1


def test_an_allocation_that_differs_otherwise_fails():
    r = _allocation_row()
    zero = [i for i in range(4) if abs(r[f"out_u{i}"]) < 1e-12]
    r[f"out_u{zero[0]}"] = 1e-4                              # beyond float32 residue
    assert C.check_file("allocation.csv", [r])["failed"] == 1
    r = _allocation_row(torque_roll=0.3)                     # achieved: unallocated 0
    assert abs(r["out_unalloc_roll"]) < 1e-12
    r["out_unalloc_roll"] += 1e-5                            # not an actuator setpoint
    assert C.check_file("allocation.csv", [r])["failed"] == 1


# ------------------------------------------------------------------ bad input
def test_format_errors_name_the_file_line_and_column(tmp_path):
    with pytest.raises(C.GoldenFormatError, match="no such directory"):
        C.read_dir(tmp_path / "nope")
    with pytest.raises(C.GoldenFormatError, match="none of the golden files"):
        C.read_dir(tmp_path)
    cols = C.FILES["allocation.csv"][0] + C.FILES["allocation.csv"][1]
    (tmp_path / "allocation.csv").write_text(",".join(cols) + "\n"
                                             + ",".join(["0.5"] * len(cols)) + "\n"
                                             + ",".join(["x"] + ["0.5"] * (len(cols) - 1)))
    with pytest.raises(C.GoldenFormatError, match=r"allocation.csv: line 3: column airmode: "
                                                  r"expected a number, got 'x'"):
        C.read_dir(tmp_path)
    (tmp_path / "allocation.csv").write_text(",".join(cols[1:]) + "\n")
    with pytest.raises(C.GoldenFormatError, match="missing column.*airmode"):
        C.read_dir(tmp_path)


def test_the_command_line_reports_bad_input_in_one_line(tmp_path):
    p = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path / "nope")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "no such directory" in p.stderr
    (tmp_path / "gyro_filters.csv").write_text("seq,reset\n0,1\n")
    p = subprocess.run([sys.executable, str(SCRIPT), str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "gyro_filters.csv: missing column" in p.stderr
