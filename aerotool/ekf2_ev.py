"""PX4 EKF2's external-vision buffer, modelled to choose a mocap rate PX4 can fuse (pure math).

PX4 main (2026-03), src/modules/ekf2/EKF:
- estimator_interface.cpp `init`: the IMU buffer holds ceil(EKF2_DELAY_MAX / EKF2_PREDICT_US)
  down-sampled IMU samples (200 ms / 10 ms = 20); every observation buffer (vision included)
  min(round(1.5 * that), the IMU buffer's length) = 20 samples;
- `setIMUData`: the delayed horizon D is the oldest buffered IMU sample (the newest - 19 x 10 ms),
  and `_min_obs_interval_us` = (newest IMU time - D) / (obs length - 1) = 10 ms;
- `setExtVisionData`: a vision sample's time is its vehicle_visual_odometry timestamp_sample -
  EKF2_EV_DELAY - dt_ekf_avg / 2 (5 ms); it is dropped ("EV data too fast") if it is not at
  least `_min_obs_interval_us` after the newest buffered one, else pushed (a full ring buffer
  overwrites its oldest sample);
- `TimestampedRingBuffer::pop_first_older_than(D)` (ev_control.cpp, once per EKF update, after
  that run's push): the newest sample with time <= D and > D - 100 ms, else nothing; with no
  sample for 2 x EV_MAX_INTERVAL (400 ms) EKF2 stops all vision fusion ("vision data stopped").

simulator_mavlink stamps the ODOMETRY with PX4's clock on arrival (SimulatorMavlink.cpp
handle_message_odometry: timestamp_sample = hrt_absolute_time()), which in lockstep is the newest
HIL_SENSOR's time; EKF2 runs on sensor_combined and may process IMU sample N only after PX4's
clock has moved on to N + lag (lockstep waits only for work queues that have work queued). A
sample then is stamped lag - 5 ms after the IMU time EKF2 has reached. At 100 Hz vision (10 ms =
the minimum interval) the 20 slots span 190 ms; with lag >= 6 ms the due sample is overwritten by
the push of the same run before the pop, every update: the pop never finds a sample again
(measured in a real PX4 ULog: docs/DEVNOTES.md).
"""

from __future__ import annotations

import math

EV_MAX_INTERVAL_US = 200_000
"""ev_control.cpp: vision older than 2 x this stops all external-vision fusion."""
POP_WINDOW_US = 100_000
"""TimestampedRingBuffer::pop_first_older_than: a sample more than 100 ms before D is stale."""


def buffer_lengths(delay_max_ms: float = 200.0, predict_us: int = 10_000) -> tuple[int, int]:
    """(IMU buffer, observation buffer) lengths of EKF2's init, samples."""
    period_ms = predict_us / 1000.0
    imu = max(2, math.ceil(delay_max_ms / period_ms))
    obs = min(int(round(delay_max_ms * 1.5 / period_ms)), imu)
    return imu, obs


class Ring:
    """TimestampedRingBuffer<extVisionSample> reduced to the sample times (us; 0 = empty)."""

    def __init__(self, size: int):
        self.buf = [0] * size
        self.size = size
        self.head = 0
        self.tail = 0
        self.first = True

    def newest(self) -> int:
        return self.buf[self.head]

    def push(self, t_us: int) -> None:
        head = self.head if self.first else (self.head + 1) % self.size
        self.buf[head] = t_us
        self.head = head
        if self.head == self.tail and not self.first:
            self.tail = (self.tail + 1) % self.size
        else:
            self.first = False

    def pop_first_older_than(self, t_us: int):
        for i in range(self.size):
            idx = (self.head - i) % self.size
            s = self.buf[idx]
            if s <= t_us < s + POP_WINDOW_US:
                if idx == self.head:
                    self.tail = self.head
                    self.first = True
                else:
                    self.tail = (idx + 1) % self.size
                self.buf[idx] = 0
                return s
            if idx == self.tail:
                return None
        return None


def replay(runs, delay_max_ms: float = 200.0, predict_us: int = 10_000,
           ev_delay_ms: float = 0.0, half_dt_us: int | None = None) -> list[int]:
    """EKF2's vision pops over a sequence of EKF2 runs, in order: each run is
    (imu_time_us, ev_stamp_us or None, delayed_horizon_us or None): the IMU sample it processes,
    the vehicle_visual_odometry timestamp_sample it received in that run (if any), and the
    delayed horizon of the EKF update it ran (if it completed a down-sampled IMU sample).
    Returns the popped sample times (us) in order. `half_dt_us`: dt_ekf_avg / 2 (default
    predict_us / 2; a real filter's average gives 4999 for 10 ms)."""
    imu_len, obs_len = buffer_lengths(delay_max_ms, predict_us)
    half = predict_us // 2 if half_dt_us is None else int(half_dt_us)
    ring = Ring(obs_len)
    min_obs = 0
    pops = []
    for imu_us, ev_us, d_us in runs:
        if d_us is not None:                         # setIMUData: a new down-sampled sample
            min_obs = (imu_us - d_us) // (obs_len - 1)
        if ev_us is not None:                        # setExtVisionData
            s = int(ev_us) - int(round(ev_delay_ms * 1000)) - half
            if s >= ring.newest() + min_obs:
                ring.push(s)
        if d_us is not None:                         # Ekf::update -> controlExternalVisionFusion
            p = ring.pop_first_older_than(d_us)
            if p is not None:
                pops.append(p)
    return pops


def steady_runs(imu_period_us: int, predict_us: int, ev_period_us: int, lag_us: int,
                phase_us: int, n_updates: int, delay_max_ms: float = 200.0):
    """EKF2 runs of a lockstep SITL whose EKF2 trails PX4's clock by a constant `lag_us`: an IMU
    sample every imu_period_us, an EKF update every predict_us / imu_period_us samples, an
    ODOMETRY arriving every ev_period_us (at `phase_us` past an EKF update's IMU time) and
    stamped on arrival, i.e. received by the run whose IMU time is lag_us earlier."""
    imu_len, _ = buffer_lengths(delay_max_ms, predict_us)
    k = max(1, round(predict_us / imu_period_us))
    n_imu = (n_updates + imu_len + 2) * k
    arrivals = {}
    t = phase_us
    while t < n_imu * imu_period_us + ev_period_us:
        arrivals[t - lag_us] = t                 # the run that sees it (the IMU grid)
        t += ev_period_us
    runs = []
    for i in range(1, n_imu + 1):
        imu_us = 1_000_000 + i * imu_period_us
        upd = i % k == 0 and i // k >= imu_len
        d_us = imu_us - (imu_len - 1) * k * imu_period_us if upd else None
        ev = arrivals.get(imu_us - 1_000_000)
        runs.append((imu_us, None if ev is None else ev + 1_000_000, d_us))
    return runs


def starves(ev_period_us: int, lag_us: int, imu_period_us: int = 2000, predict_us: int = 10_000,
            delay_max_ms: float = 200.0, ev_delay_ms: float = 0.0, n_updates: int = 200) -> bool:
    """True when, for some phase of the ODOMETRY against EKF2's updates, EKF2 would go
    2 x EV_MAX_INTERVAL without a vision sample (and stop vision fusion) at a constant lag."""
    for phase in range(0, ev_period_us, imu_period_us):
        runs = steady_runs(imu_period_us, predict_us, ev_period_us, lag_us, phase, n_updates,
                           delay_max_ms)
        pops = replay(runs, delay_max_ms, predict_us, ev_delay_ms)
        last = runs[-1][0]
        times = [runs[0][0]] + pops + [last]
        if len(pops) < 2 or max(b - a for a, b in zip(times[1:], times[2:])) \
                > 2 * EV_MAX_INTERVAL_US or last - pops[-1] > 2 * EV_MAX_INTERVAL_US:
            return True
    return False


def safe_lag_us(ev_period_us: int, imu_period_us: int = 2000, predict_us: int = 10_000,
                delay_max_ms: float = 200.0, ev_delay_ms: float = 0.0,
                limit_us: int = 100_000) -> int:
    """The largest constant EKF2 lag behind PX4's clock (a multiple of the IMU period, up to
    limit_us) at which no phase starves the vision buffer; -1 if even no lag does."""
    best = -1
    lag = 0
    while lag <= limit_us:
        if starves(ev_period_us, lag, imu_period_us, predict_us, delay_max_ms, ev_delay_ms):
            return best
        best = lag
        lag += imu_period_us
    return best
