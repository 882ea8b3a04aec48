<?xml version="1.0"?>
<!-- aerotool's private MAVLink dialect: pymavlink's bundled common.xml plus TOOL_WRENCH.
     60100-60199 is unallocated in MAVLink's registry. Generated with mavgen into a cache at
     first use (wirelog.dialect), never into site-packages. -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>60</dialect>
  <messages>
    <message id="60150" name="TOOL_WRENCH">
      <description>Tool-tip force/torque sensor: the wrench of the environment ON the tool, in the sensor frame (body FRD).</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulated time since plant boot) of the sample.</field>
      <field type="float[3]" name="force" units="N">Force of the environment on the tool tip, body FRD.</field>
      <field type="float[3]" name="torque" units="N.m">Torque of the environment on the tool tip, body FRD.</field>
    </message>
  </messages>
</mavlink>
