"""`aerotool plant` user mistakes: one line, exit 2, no traceback."""

import subprocess
import sys

CLI = [sys.executable, "-m", "aerotool.cli"]


def test_plant_log_in_a_missing_folder_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "no" / "such" / "plant.mcap"
    r = subprocess.run(CLI + ["plant", "--log", str(bad), "--quiet"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in r.stderr
