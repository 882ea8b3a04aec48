"""`aerotool analyze`: JSON keys and types, human output, one-line errors with exit 2."""

import json
import math
import subprocess
import sys

import pytest

from aerotool.cli import main

G = 9.81


def _json(capsys, *argv):
    rc = main(["analyze", *argv, "--json"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert out.err == ""
    return json.loads(out.out)


def _cli(*argv):
    return subprocess.run([sys.executable, "-m", "aerotool.cli", "analyze", *argv],
                          capture_output=True, text=True)


def test_json_keys_and_types(capsys):
    o = _json(capsys, "--tool", "0.35,0,-0.3")
    assert set(o) == {"tool", "alpha", "equilibria", "theorem1_necessary_condition_met",
                      "planar_escape_pitch_rate_rad_s"}
    assert o["tool"] == [0.35, 0.0, -0.3]
    assert o["alpha"] == pytest.approx(math.hypot(0.35, 0.3), rel=1e-15)
    assert o["theorem1_necessary_condition_met"] is True
    assert o["planar_escape_pitch_rate_rad_s"] == pytest.approx(3.19, abs=0.005)
    assert len(o["equilibria"]) == 2
    for e in o["equilibria"]:
        assert set(e) == {"state", "eigenvalues", "closed_form_lambda_sq", "thrust_n", "verdict"}
        assert len(e["state"]) == 4 and all(isinstance(v, float) for v in e["state"])
        assert len(e["eigenvalues"]) == 4
        assert all(len(p) == 2 and all(isinstance(v, float) for v in p) for p in e["eigenvalues"])
        assert len(e["closed_form_lambda_sq"]) == 2
        assert isinstance(e["thrust_n"], float)
        assert e["verdict"] in ("unstable", "center")
    o0, o1 = o["equilibria"]
    assert o0["state"] == [0.0, 0.0, 0.0, 0.0]
    assert o1["state"] == pytest.approx([0.0, math.pi, 0.0, 0.0])
    assert (o0["verdict"], o1["verdict"]) == ("center", "unstable")
    a2 = 0.35 ** 2 + 0.3 ** 2
    assert o0["closed_form_lambda_sq"] == pytest.approx([G / -0.3, G * -0.3 / a2], rel=1e-14)
    assert o0["thrust_n"] == pytest.approx(1.5 * G) and o1["thrust_n"] == pytest.approx(-1.5 * G)
    # origin eigenvalues: +-i sqrt(g/0.3) and +-i sqrt(0.3 g/a2)
    ims = sorted(im for _, im in o0["eigenvalues"])
    w1, w2 = math.sqrt(G / 0.3), math.sqrt(0.3 * G / a2)
    assert ims == pytest.approx([-w1, -w2, w2, w1], abs=1e-9)


def test_json_tool_below_mass_and_theorem1_not_met(capsys):
    o = _json(capsys, "--tool", "0.2,0,0.35", "--mass", "2")
    assert o["theorem1_necessary_condition_met"] is False
    assert [e["verdict"] for e in o["equilibria"]] == ["unstable", "center"]
    assert o["equilibria"][0]["thrust_n"] == pytest.approx(2 * G)
    assert max(re for re, _ in o["equilibria"][0]["eigenvalues"]) == pytest.approx(
        math.sqrt(G / 0.35), rel=1e-12)
    assert o["planar_escape_pitch_rate_rad_s"] == 0.0


def test_json_simulation_object(capsys):
    o = _json(capsys, "--tool", "0.35,0,-0.3", "--simulate", "0,0,0.05,-6")
    s = o["simulation"]
    assert s["nu3"] == "none" and s["eps"] is None and s["k"] == 0.0
    assert s["escaped"] is True and s["escape_time_s"] == pytest.approx(0.15, abs=0.005)
    assert s["initial_state"] == [0.0, 0.0, 0.05, -6.0]
    for key in ("max_tilt_deg", "max_nu_rad_s", "max_nu12_rad_s", "max_abs_nu3_rad_s",
                "min_thrust_n", "t_end_s", "duration_s"):
        assert isinstance(s[key], float)
    o = _json(capsys, "--tool", "0.35,0,-0.3", "--simulate", "0,0,0.05,-6", "--nu3", "stabilize",
              "--eps", "1", "--duration", "5")
    s = o["simulation"]
    assert s["nu3"] == "stabilize" and s["eps"] == 1.0
    assert s["k"] == pytest.approx(0.35 / 0.3)
    assert s["escaped"] is False and s["escape_time_s"] is None
    assert s["t_end_s"] == pytest.approx(5.0) and s["max_abs_nu3_rad_s"] > 10.0
    # the linearisation with (26): (s^2 - g/d3)(s^2 - g (d3^2 + eps d1^2)/(d3 alpha^2))
    eq = s["equilibria_with_nu3_action"]
    a2 = 0.35 ** 2 + 0.3 ** 2
    assert eq[0]["closed_form_lambda_sq"] == pytest.approx(
        [G / -0.3, G * (0.09 + 0.35 ** 2) / (-0.3 * a2)], rel=1e-14)
    assert set(o) - {"simulation"} == {"tool", "alpha", "equilibria",
                                       "theorem1_necessary_condition_met",
                                       "planar_escape_pitch_rate_rad_s"}


def test_human_output(capsys):
    rc = main(["analyze", "--tool", "0.15,0,-0.4", "--simulate", "0.1,0.1,0,0"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "verdict: center" in out and "verdict: unstable" in out
    assert "stability of the origin): met (d3 = -0.4 m" in out
    assert "5.862 rad/s" in out and "nu2 < 0" in out
    assert "bounded: max tilt 8.5 deg" in out
    assert "-14.715 N" in out and "14.715 N" in out


@pytest.mark.parametrize("argv, needle", [
    (["--tool", "0.35,0.1,-0.3"], "d2 = 0"),
    (["--tool", "0.35,0,0"], "d3 != 0"),
    (["--tool", "0.35,0"], "3 comma-separated"),
    (["--tool", "a,b,c"], "3 comma-separated"),
    ([], "--tool"),
    (["--tool", "0.35,0,-0.3", "--mass", "-1"], "--mass"),
    (["--tool", "0.35,0,-0.3", "--simulate", "0,0,1"], "--simulate"),
    (["--tool", "0.35,0,-0.3", "--nu3", "spin"], "--nu3"),
    (["--tool", "0.35,0,-0.3", "--eps", "0"], "--eps"),
    (["--tool", "0.35,0,-0.3", "--duration", "nan"], "--duration"),
])
def test_user_mistakes_one_line_exit_2(capsys, argv, needle):
    rc = main(["analyze", *argv])
    out = capsys.readouterr()
    assert rc == 2 and out.out == ""
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("aerotool analyze: ") and needle in lines[0]


def test_d2_nonzero_subprocess_one_line_no_traceback():
    r = _cli("--tool", "0.35,0.05,-0.3", "--json")
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "d2 = 0" in lines[0]
    assert "Traceback" not in r.stderr


def test_negative_d1_with_equals_sign(capsys):
    o = _json(capsys, "--tool=-0.35,0,-0.3")
    assert o["tool"] == [-0.35, 0.0, -0.3]
    assert o["planar_escape_pitch_rate_rad_s"] == pytest.approx(3.19, abs=0.005)
