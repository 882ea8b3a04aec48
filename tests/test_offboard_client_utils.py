"""Small pieces of the offboard shell: connection URLs and signing keys."""

import pytest

from mission.model import MissionError, parse_mission
from offboard.client import parse_connect
from wirelog.signing import load_key


@pytest.mark.parametrize("url, expected", [
    ("udpin:0.0.0.0:14540", ("0.0.0.0", 14540)),
    ("udpin://127.0.0.1:14541", ("127.0.0.1", 14541)),
])
def test_parse_connect(url, expected):
    assert parse_connect(url) == expected


@pytest.mark.parametrize("url", ["tcp:1.2.3.4:5", "udpin:0.0.0.0", "udpin:host:99999", "udpin::14540"])
def test_parse_connect_rejects(url):
    with pytest.raises(ValueError) as e:
        parse_connect(url)
    assert "--connect" in str(e.value)


def test_signing_key_from_mission_relative_path(tmp_path):
    (tmp_path / "k.bin").write_bytes(bytes(range(32)))
    m = parse_mission('[link]\nsigning_key_file = "k.bin"\n', str(tmp_path / "m.toml"))
    assert load_key(None, m) == bytes(range(32))


def test_signing_key_wrong_size_is_one_line(tmp_path):
    (tmp_path / "k.bin").write_bytes(b"short")
    m = parse_mission("", str(tmp_path / "m.toml"))
    with pytest.raises(MissionError) as e:
        load_key(str(tmp_path / "k.bin"), m)
    assert "32-byte" in str(e.value) and "5 bytes" in str(e.value)


def test_no_key_by_default():
    assert load_key(None, parse_mission("")) is None


def test_progress_line_survives_free_flight_and_nan_fields():
    """Found flying on a terminal: in free flight law is None and f_h NaN."""
    import io

    from offboard.main import progress_printer

    out = io.StringIO()
    show = progress_printer(out)
    show({"t_s": 0.0, "phase": "preflight", "law": None, "force_normal_n": float("nan"),
          "force_desired_n": None})
    show({"t_s": 1.0, "phase": "force", "law": "force", "force_normal_n": 6.04,
          "force_desired_n": 6.0})
    lines = out.getvalue().split("\r")
    assert "law free" in lines[1] and "f_h =      -" in lines[1]
    assert "f_h =   6.04 N (f_d  6.00)" in lines[2]


def test_offboard_unwritable_log_is_one_line_exit_2(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "offboard", "--log",
                        str(tmp_path / "no" / "such" / "dir" / "x.mcap"), "--quiet"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "--log" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
