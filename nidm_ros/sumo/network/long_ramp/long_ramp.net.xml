<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" limitTurnSpeed="5.500" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.000,0.000" convBoundary="0.000,1.875,10500.000,5.625" origBoundary="0.000,1.875,10500.000,5.625" projParameter="!"/>

    <edge id="beyond" from="highway_end" to="far_away" priority="-1" spreadType="center">
        <lane id="beyond_0" index="0" speed="40.000" length="10000.000" width="3.750" shape="500.000,5.625 10500.000,5.625"/>
    </edge>
    <edge id="highway" from="highway_start" to="gore" priority="-1" spreadType="center" length="200.000" shape="0.000,5.625 200.000,5.625">
        <lane id="highway_0" index="0" speed="40.000" length="200.000" width="3.750" shape="0.000,5.625 200.000,5.625"/>
    </edge>
    <edge id="highway_after" from="lane_drop" to="highway_end" priority="-1" spreadType="center" length="150.000">
        <lane id="highway_after_0" index="0" speed="40.000" length="150.000" width="3.750" shape="350.000,5.625 500.000,5.625"/>
    </edge>
    <edge id="onramp" from="onramp_start" to="gore" priority="-1" spreadType="center" length="200.000" shape="0.000,1.875 200.000,1.875">
        <lane id="onramp_0" index="0" speed="40.000" length="200.000" width="3.750" shape="0.000,1.875 200.000,1.875"/>
    </edge>
    <edge id="weave" from="gore" to="lane_drop" priority="-1" spreadType="center" length="150.000" shape="200.000,3.750 350.000,3.750">
        <lane id="weave_0" index="0" allow="custom1" speed="40.000" length="150.000" width="3.750" acceleration="1" shape="200.000,1.875 350.000,1.875"/>
        <lane id="weave_1" index="1" speed="40.000" length="150.000" width="3.750" shape="200.000,5.625 350.000,5.625"/>
    </edge>

    <junction id="far_away" type="dead_end" x="10500.000" y="5.625" incLanes="beyond_0" intLanes="" shape="10500.000,3.750 10500.000,7.500"/>
    <junction id="gore" type="priority" x="200.000" y="3.750" incLanes="highway_0 onramp_0" intLanes="" shape="200.000,7.500 200.000,0.000 200.000,7.500" radius="0.000">
        <request index="0" response="00" foes="00"/>
        <request index="1" response="00" foes="00"/>
    </junction>
    <junction id="highway_end" type="priority" x="500.000" y="5.625" incLanes="highway_after_0" intLanes="" shape="500.000,7.500 500.000,3.750 500.000,7.500" radius="0.000">
        <request index="0" response="0" foes="0"/>
    </junction>
    <junction id="highway_start" type="dead_end" x="0.000" y="5.625" incLanes="" intLanes="" shape="0.000,7.500 0.000,3.750"/>
    <junction id="lane_drop" type="priority" x="350.000" y="5.625" incLanes="weave_0 weave_1" intLanes="" shape="350.000,7.500 350.000,0.000 350.000,7.500" radius="0.000">
        <request index="0" response="0" foes="0"/>
    </junction>
    <junction id="onramp_start" type="dead_end" x="0.000" y="1.875" incLanes="" intLanes="" shape="0.000,3.750 0.000,0.000"/>

    <connection from="highway" to="weave" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from="highway_after" to="beyond" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="onramp" to="weave" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="weave" to="highway_after" fromLane="1" toLane="0" dir="s" state="M"/>

</net>
