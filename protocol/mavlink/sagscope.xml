<?xml version="1.0"?>
<!--
  sagscope's slim MAVLink dialect: minimal.xml plus wire-identical copies of two common.xml
  messages. TUNNEL (385) is declared WITHOUT the MAV_TUNNEL_PAYLOAD_TYPE enum so that payload
  types in the local range (>= 32768) decode; field names, types and order are unchanged, so
  CRC_EXTRA stays 147 and stock parsers (pymavlink's common dialect) read our frames.
  NAMED_VALUE_FLOAT (251, CRC_EXTRA 170) carries sag readouts to a GCS.
-->
<mavlink>
  <include>minimal.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <messages>
    <message id="251" name="NAMED_VALUE_FLOAT">
      <description>Send a key-value pair as float.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="char[10]" name="name" instance="true">Name of the debug variable</field>
      <field type="float" name="value">Floating point value</field>
    </message>
    <message id="385" name="TUNNEL">
      <description>Message for transporting "arbitrary" variable-length data from one component to another.</description>
      <field type="uint8_t" name="target_system">System ID (can be 0 for broadcast, but this is discouraged)</field>
      <field type="uint8_t" name="target_component">Component ID (can be 0 for broadcast, but this is discouraged)</field>
      <field type="uint16_t" name="payload_type">A code that identifies the content of the payload; sagscope uses 32800 (local range).</field>
      <field type="uint8_t" name="payload_length">Length of the data transported in payload</field>
      <field type="uint8_t[128]" name="payload">Variable length payload of payload_length bytes.</field>
    </message>
  </messages>
</mavlink>
