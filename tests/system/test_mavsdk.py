"""A real client flies the plant: MAVSDK (4.x, the native binding) against `aerotool plant`.

The plant runs as its own process in real time on a PX4 SITL instance offset; MAVSDK connects at
udpin://0.0.0.0:<14540+N> as a ground station, must see a PX4 autopilot, arms, starts offboard
with attitude-rate setpoints, climbs with thrust above hover, and sees the failsafe (the mode
leaves OFFBOARD) once its setpoints stop. Bounded in time; nothing is skipped.
"""

from __future__ import annotations
import pytest

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from mavsdk import (Autopilot, ComponentType, Configuration, Mavsdk, Vehicle, log_subscribe,
                    log_unsubscribe)
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.offboard import AttitudeRate, Offboard
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry

from aerotool.mission.model import G_M_S2, default_mission_path, load_mission
from aerotool.wire import px4

REPO = Path(__file__).resolve().parents[2]
MISSION = load_mission(default_mission_path())
HOVER_NORM = MISSION.vehicle.mass_kg * G_M_S2 / MISSION.vehicle.max_thrust_n
CLIMB_NORM = HOVER_NORM + 0.12          # thrust above hover: about 2.4 m/s^2 up





def _wait(pred, timeout_s: float, poll_s: float = 0.02):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(poll_s)
    return pred()


@pytest.mark.flight
def test_mavsdk_arms_flies_offboard_and_sees_the_failsafe():
    n = px4.free_instance(120, 520, 11)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    plant = subprocess.Popen([sys.executable, "-m", "aerotool.cli", "plant", "--instance", str(n)],
                             cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    mavsdk_log = []
    log_subscribe(lambda level, msg, file, line: mavsdk_log.append(msg) or True)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection(f"udpin://0.0.0.0:{px4.CLIENT_API_PORT + n}").name \
            == "SUCCESS"
        system = sdk.first_autopilot(20.0)
        assert system is not None, "no autopilot seen"
        assert system.has_autopilot()
        assert system.autopilot_type() == Autopilot.PX4
        assert system.get_system_id() == px4.sitl_sysid(n)         # PX4 SITL: instance + 1
        tel, action, offboard = Telemetry(system), Action(system), Offboard(system)
        texts, lock = [], threading.Lock()

        def on_text(st, _ud=None):
            with lock:
                texts.append(st.text)

        tel.subscribe_status_text(on_text)
        assert _wait(lambda: tel.flight_mode() == FlightMode.HOLD, 5.0)
        assert _wait(lambda: tel.landed_state() == LandedState.ON_GROUND, 5.0)
        assert system.vehicle_type() == Vehicle.MULTICOPTER
        assert not tel.armed()

        # arm (the plant refuses during its first second: EKF convergence)
        def try_arm():
            try:
                action.arm()
                return True
            except ActionError:
                return False
        assert _wait(try_arm, 8.0, poll_s=0.25), "arming was never accepted"
        assert _wait(tel.armed, 2.0)
        # arming opens with the estimate (1 s); its first LOCAL_POSITION_NED may come a stream
        # tick later: a client waits for a position before it takes one
        assert _wait(lambda: math.isfinite(tel.position_velocity_ned().position.down_m), 2.0)
        z0 = tel.position_velocity_ned().position.down_m

        # offboard: a stream of attitude-rate setpoints first (>= 2 Hz for >= 1 s), then start
        sp = AttitudeRate(0.0, 0.0, 0.0, CLIMB_NORM)
        t_end = time.monotonic() + 1.3
        while time.monotonic() < t_end:
            offboard.set_attitude_rate(sp)
            time.sleep(0.05)
        offboard.start()
        assert _wait(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3.0)
        assert offboard.is_active()

        # climb: thrust above hover, zero rates
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            offboard.set_attitude_rate(sp)
            time.sleep(0.05)
        z1 = tel.position_velocity_ned().position.down_m
        assert z0 - z1 > 0.8, f"no altitude gained: down {z0:.2f} -> {z1:.2f} m"
        assert tel.flight_mode() == FlightMode.OFFBOARD
        assert tel.landed_state() == LandedState.IN_AIR

        # the setpoints stop (the offboard plugin goes away): the failsafe takes over
        t_stop = time.monotonic()
        offboard.destroy()
        assert _wait(lambda: tel.flight_mode() != FlightMode.OFFBOARD, 4.0)
        took = time.monotonic() - t_stop
        assert 0.7 < took < 2.5, f"failsafe after {took:.2f} s (COM_OF_LOSS_T = 1 s)"
        # `aerotool plant` without a mission: PX4 SITL's open field, COM_OBL_RC_ACT 0 (Position)
        # -> Return without RC, as PX4 does
        assert tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH
        assert _wait(lambda: any("Failsafe activated" in t for t in list(texts)), 2.0), texts
        assert tel.armed()
        # Return climbs to RTL_RETURN_ALT first: it stays up
        assert _wait(lambda: tel.position_velocity_ned().position.down_m < z0 - 1.0, 6.0)
    finally:
        sdk.destroy()
        log_unsubscribe()
        plant.send_signal(signal.SIGTERM)
        try:
            _, err = plant.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            plant.kill()
            _, err = plant.communicate()
    assert plant.returncode == 0, err
