<?xml version="1.0" encoding="UTF-8"?>
<!-- Edges of the long-ramp merge. "weave" is the 2-lane section 200-350 m: lane 0 is the
     acceleration lane, open to ramp traffic only (vClass custom1) and ending hard at x = 350 m;
     lane 1 is the main road. "beyond" continues the main road for 10 km. -->
<edges>
  <edge id="highway" from="highway_start" to="gore" numLanes="1" speed="40" spreadType="center"
        shape="0,5.625 200,5.625" length="200"/>
  <edge id="onramp" from="onramp_start" to="gore" numLanes="1" speed="40" spreadType="center"
        shape="0,1.875 200,1.875" length="200"/>
  <edge id="weave" from="gore" to="lane_drop" numLanes="2" speed="40" spreadType="center"
        shape="200,3.75 350,3.75" length="150">
    <lane index="0" allow="custom1"/>
  </edge>
  <edge id="highway_after" from="lane_drop" to="highway_end" numLanes="1" speed="40" spreadType="center"
        shape="350,5.625 500,5.625" length="150"/>
  <edge id="beyond" from="highway_end" to="far_away" numLanes="1" speed="40" spreadType="center"/>
</edges>
