"""aerotool/ekf2_ev.py: the model of PX4 EKF2's external-vision buffer that explains why real PX4
stopped fusing 100 Hz mocap mid-push (docs/DEVNOTES.md), and fly's refusal of such a rate."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from aerotool import ekf2_ev, px4sitl

ROOT = Path(__file__).resolve().parents[2]


def test_buffer_lengths_are_ekf2s_for_its_defaults():
    assert ekf2_ev.buffer_lengths(200.0, 10_000) == (20, 20)      # capped by the IMU buffer
    assert ekf2_ev.buffer_lengths(100.0, 10_000) == (10, 10)
    assert ekf2_ev.buffer_lengths(200.0, 5_000) == (40, 40)


def test_the_ring_pops_the_newest_sample_not_after_the_horizon_and_drops_older_ones():
    r = ekf2_ev.Ring(4)
    for t in (1_000, 2_000, 3_000):
        r.push(t)
    assert r.pop_first_older_than(2_500) == 2_000
    assert r.pop_first_older_than(2_600) is None          # 1_000 went with the pop: older
    assert r.pop_first_older_than(3_000) == 3_000
    for t in (10_000, 20_000, 30_000, 40_000, 50_000):    # a full ring overwrites its oldest
        r.push(t)
    assert r.pop_first_older_than(15_000) is None
    assert r.pop_first_older_than(150_000) is None        # 100 ms past the newest: stale


def _lag_steps(lags_us, per_update=5, imu_us=2000, ev_every=5, phase=3):
    """EKF2 runs with a lag (us) per EKF update: vision every ev_every IMU samples, arriving
    `phase` IMU periods after an update's IMU time (6 ms in the ULog), seen by the run `lag`
    earlier."""
    runs, t0 = [], 1_000_000
    n = 0
    arrivals = {}
    for lag in lags_us:
        for _ in range(per_update):
            n += 1
            t = t0 + n * imu_us
            if (n - phase) % ev_every == 0:
                arrivals[t - lag] = t
    n = 0
    for lag in lags_us:
        for _ in range(per_update):
            n += 1
            t = t0 + n * imu_us
            d = t - 19 * per_update * imu_us if n % per_update == 0 and n >= 20 * per_update \
                else None
            runs.append((t, arrivals.get(t), d))
    return runs


def test_100_hz_vision_starves_once_ekf2_trails_the_clock_by_6_ms_as_in_the_px4_ulog():
    """ULog of the failed run: EKF2 received each ODOMETRY 4 ms, then 6 ms after its IMU time;
    from the switch on no sample was popped (fusion stopped 400 ms later)."""
    lags = [4000] * 300 + [6000] * 300
    pops = ekf2_ev.replay(_lag_steps(lags))
    switch = 1_000_000 + 300 * 5 * 2000
    before = [p for p in pops if p < switch]
    end = switch + 300 * 5 * 2000 - 250_000         # the runs' last 250 ms lack later vision
    after = [p for p in pops if switch <= p < end]
    assert len(before) > 250 and max(b - a for a, b in zip(before[200:], before[201:])) == 10_000
    assert after == []
    # the same lags with vision every 20 ms: every sample is popped, before and after
    pops = ekf2_ev.replay(_lag_steps(lags, ev_every=10))
    late = [p for p in pops if p >= switch]
    assert len(late) >= 140 and max(b - a for a, b in zip(late, late[1:])) == 20_000


def test_which_rates_and_lags_starve():
    assert not ekf2_ev.starves(10_000, 4000)
    assert ekf2_ev.starves(10_000, 6000)
    assert ekf2_ev.safe_lag_us(10_000, limit_us=20_000) == 4000
    assert ekf2_ev.safe_lag_us(20_000, limit_us=40_000) == 40_000
    # EKF2_EV_DELAY shifts every sample back: 10 ms buys 10 ms of lag (and 10 ms of staleness)
    assert ekf2_ev.safe_lag_us(10_000, ev_delay_ms=10.0, limit_us=40_000) == 14_000


def test_fly_refuses_a_mocap_rate_px4_cannot_buffer(tmp_path):
    from aerotool.mission.model import load_mission, parse_mission

    text = (ROOT / "mission" / "wall.toml").read_text()
    assert px4sitl.mocap_rate_error(load_mission(ROOT / "mission" / "wall.toml")) is None
    fast = text.replace("mocap_rate_hz = 50", "mocap_rate_hz = 100")
    assert fast != text
    why = px4sitl.mocap_rate_error(parse_mission(fast, "fast.toml"))
    assert why and "100 Hz" in why and "at most 50 Hz" in why
    assert re.search(r"trails PX4's clock by \d+ ms", why), why   # the lag that kills it
    (tmp_path / "fast.toml").write_text(fast)
    b = tmp_path / "build"
    (b / "etc" / "init.d-posix").mkdir(parents=True)
    (b / "etc" / "init.d-posix" / "rcS").write_text("# not PX4: a test folder\n")
    (b / "bin").mkdir()
    (b / "bin" / "px4").write_text("#!/bin/sh\nexit 3\n")
    (b / "bin" / "px4").chmod(0o755)
    r = subprocess.run([sys.executable, "-m", "aerotool.cli", "fly", "--quiet", "--autopilot",
                        "px4", "--px4", str(b), str(tmp_path / "fast.toml")], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "fast.toml: [simulator] mocap_rate_hz" in lines[0]
    assert not list(tmp_path.glob("*.px4"))                      # refused before anything ran
