<?xml version="1.0" encoding="UTF-8"?>
<!-- A second ramp merge, as a user's SUMO scenario: the project's road with a 150 m acceleration
     lane (x = 200-350 m) instead of 100 m, and edge names of its own. x along the road [m], y the
     built-in world's lateral coordinate (ramp centre 1.875 m, main centre 5.625 m).
     radius 0: no junction area, so the edges keep their full length. -->
<nodes>
  <node id="highway_start" x="0" y="5.625"/>
  <node id="onramp_start" x="0" y="1.875"/>
  <node id="gore" x="200" y="3.75" radius="0"/>
  <node id="lane_drop" x="350" y="5.625" radius="0"/>
  <node id="highway_end" x="500" y="5.625" radius="0"/>
  <node id="far_away" x="10500" y="5.625"/>
</nodes>
