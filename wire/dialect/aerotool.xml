<?xml version="1.0"?>
<!-- aerotool's private MAVLink dialect: pymavlink's bundled common.xml plus TOOL_WRENCH, and two
     standard messages PX4 sends that pymavlink's bundled common.xml lacks: PROTOCOL_VERSION (300,
     MAVLink's common.xml) and CURRENT_MODE (436, pymavlink's development.xml), both defined
     field for field as upstream (the same CRC extra).
     60100-60199 is unallocated in MAVLink's registry. Generated with mavgen into a cache at
     first use (wirelog.dialect), never into site-packages. -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>60</dialect>
  <messages>
    <message id="300" name="PROTOCOL_VERSION">
      <description>Version and capability of protocol version (the answer to MAV_CMD_REQUEST_PROTOCOL_VERSION).</description>
      <field type="uint16_t" name="version">Currently active MAVLink version number * 100: v1.0 is 100, v2.0 is 200, etc.</field>
      <field type="uint16_t" name="min_version">Minimum MAVLink version supported</field>
      <field type="uint16_t" name="max_version">Maximum MAVLink version supported (set to the same value as version by default)</field>
      <field type="uint8_t[8]" name="spec_version_hash">The first 8 bytes (not characters printed in hex!) of the git hash.</field>
      <field type="uint8_t[8]" name="library_version_hash">The first 8 bytes (not characters printed in hex!) of the git hash.</field>
    </message>
    <message id="436" name="CURRENT_MODE">
      <description>Get the current mode.</description>
      <field type="uint8_t" name="standard_mode" enum="MAV_STANDARD_MODE">Standard mode.</field>
      <field type="uint32_t" name="custom_mode">A bitfield for use for autopilot-specific flags</field>
      <field type="uint32_t" name="intended_custom_mode" invalid="0">The custom_mode of the mode that was last commanded by the user. 0 indicates the intended custom mode is unknown/not supplied</field>
    </message>
    <message id="60150" name="TOOL_WRENCH">
      <description>Tool-tip force/torque sensor: the wrench of the environment ON the tool, in the sensor frame (body FRD).</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since plant boot) of the sample.</field>
      <field type="float[3]" name="force" units="N">Force of the environment on the tool tip, body FRD.</field>
      <field type="float[3]" name="torque" units="N.m">Torque of the environment on the tool tip, body FRD.</field>
    </message>
  </messages>
</mavlink>
