"""The plant's MAVLink endpoint (the shell around `PlantCore`), split like PX4's mavlink module.

Rooms (server, timing, link, receiver, commands, parameters, missions, streams, ids):
docs/DEVNOTES.md "sitl_plant/" and "The endpoint as built"; the contract
docs/WIRE.md; docs/PERFORMANCE.md rules 2-3 shape the I/O; message fields wire.wire.
"""

from .link import BindError
from .server import PlantServer
from .streams import API_INTERVALS_US, GCS_INTERVALS_US, STREAM_ORDER, severity_level
from .timing import Timing

__all__ = ["PlantServer", "Timing", "BindError", "API_INTERVALS_US", "GCS_INTERVALS_US",
           "STREAM_ORDER", "severity_level"]
