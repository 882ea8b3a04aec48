"""The plant as PX4's simulator (`aerotool plant --autopilot px4`): PX4's simulator_mavlink
module connects as a TCP client to 4560 + instance; the plant sends HIL_SENSOR, HIL_GPS,
HIL_STATE_QUATERNION and HEARTBEAT and flies PX4's HIL_ACTUATOR_CONTROLS through its physics.

Rooms: `fields` (the message field rules, pure), `noise` (sensor noise and bias, pure), `motors`
(motor commands -> rotor thrusts -> wrench, pure), `world` (what the sensors see of one physics
state: field, pressure, geodetic position; pure), `server` (`SimulatorServer`: sockets, the
lockstep / real-time loop, the F/T sensor device, the log). docs/px4.md "The plant as PX4's
simulator" has the contract; docs/DEVNOTES.md the map.
"""

from .server import PX4Silent, SimulatorServer

__all__ = ["SimulatorServer", "PX4Silent"]
