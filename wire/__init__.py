"""The wire: what the plant and the offboard processes share at run time (docs/WIRE.md).

A shared leaf (imports neither side nor the top layer, nor the run log): the MAVLink dialect
(`dialect`, common + TOOL_WRENCH) and its fast codec (`fastlink`), the field rules both sides
apply (`wire`), PX4's conventions (`px4`), signing keys (`signing`), the link's fault model
(`faults`, over the wire and in process), and the helpers of the process pair `aerotool fly`
starts (`lifeline`: a child dies with its parent; `perf`: run statistics, CPU pinning, the heap
settled before the real-time loop).
"""
