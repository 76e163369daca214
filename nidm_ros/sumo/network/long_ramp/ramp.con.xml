<?xml version="1.0" encoding="UTF-8"?>
<!-- The main road continues on the weave section's lane 1, the ramp on its lane 0 (the
     acceleration lane); only lane 1 continues past x = 350 m, so lane 0 ends hard. -->
<connections>
  <connection from="highway" to="weave" fromLane="0" toLane="1"/>
  <connection from="onramp" to="weave" fromLane="0" toLane="0"/>
  <connection from="weave" to="highway_after" fromLane="1" toLane="0"/>
</connections>
