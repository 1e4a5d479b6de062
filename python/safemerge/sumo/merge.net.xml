<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-18T11:28:06.271827+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="merge.nod.xml"/>
        <edge-files value="merge.edg.xml"/>
        <connection-files value="merge.con.xml"/>
    </input>

    <output>
        <output-file value="merge.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="-600.00,-62.20,700.00,4.80" origBoundary="-600.00,-62.20,700.00,4.80" projParameter="!"/>

    <edge id=":accel_end_0" function="internal">
        <lane id=":accel_end_0_0" index="0" speed="33.33" length="8.00" shape="246.00,-0.00 254.00,-0.00"/>
        <lane id=":accel_end_0_1" index="1" speed="33.33" length="8.00" shape="246.00,3.20 254.00,3.20"/>
    </edge>
    <edge id=":merge_0" function="internal">
        <lane id=":merge_0_0" index="0" speed="33.33" length="3.00" shape="-1.50,-0.00 1.50,-0.00"/>
        <lane id=":merge_0_1" index="1" speed="33.33" length="3.00" shape="-1.50,3.20 1.50,3.20"/>
    </edge>
    <edge id=":merge_2" function="internal">
        <lane id=":merge_2_0" index="0" speed="29.16" length="3.00" shape="-1.50,-3.20 1.50,-3.20"/>
    </edge>

    <edge id="main_down" from="accel_end" to="main_out" priority="3">
        <lane id="main_down_0" index="0" speed="33.33" length="446.00" shape="254.00,-0.00 700.00,-0.00"/>
        <lane id="main_down_1" index="1" speed="33.33" length="446.00" shape="254.00,3.20 700.00,3.20"/>
    </edge>
    <edge id="main_up" from="main_in" to="merge" priority="3">
        <lane id="main_up_0" index="0" speed="33.33" length="598.50" shape="-600.00,-0.00 -1.50,-0.00"/>
        <lane id="main_up_1" index="1" speed="33.33" length="598.50" shape="-600.00,3.20 -1.50,3.20"/>
    </edge>
    <edge id="merge_zone" from="merge" to="accel_end" priority="3">
        <lane id="merge_zone_0" index="0" speed="33.33" length="244.50" acceleration="1" shape="1.50,-3.20 246.00,-3.20"/>
        <lane id="merge_zone_1" index="1" speed="33.33" length="244.50" shape="1.50,-0.00 246.00,-0.00"/>
        <lane id="merge_zone_2" index="2" speed="33.33" length="244.50" shape="1.50,3.20 246.00,3.20"/>
    </edge>
    <edge id="ramp" from="ramp_in" to="merge" priority="1" spreadType="center" shape="-250.00,-62.20 -30.00,-3.20 0.00,-3.20">
        <lane id="ramp_0" index="0" speed="25.00" length="256.27" shape="-250.00,-62.20 -30.00,-3.20 -1.50,-3.20"/>
    </edge>

    <junction id="accel_end" type="priority" x="250.00" y="4.80" incLanes="merge_zone_0 merge_zone_1 merge_zone_2" intLanes=":accel_end_0_0 :accel_end_0_1" shape="254.00,4.80 254.00,-1.60 250.97,-2.43 249.03,-3.97 247.79,-4.56 246.00,-4.80 246.00,4.80">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="main_in" type="dead_end" x="-600.00" y="4.80" incLanes="" intLanes="" shape="-600.00,4.80 -600.00,-1.60"/>
    <junction id="main_out" type="dead_end" x="700.00" y="4.80" incLanes="main_down_0 main_down_1" intLanes="" shape="700.00,-1.60 700.00,4.80"/>
    <junction id="merge" type="priority" x="0.00" y="4.80" incLanes="main_up_0 main_up_1 ramp_0" intLanes=":merge_0_0 :merge_0_1 :merge_2_0" shape="1.50,4.80 1.50,-4.80 -1.50,-4.80 -1.50,4.80">
        <request index="0" response="000" foes="000" cont="0"/>
        <request index="1" response="000" foes="000" cont="0"/>
        <request index="2" response="000" foes="000" cont="0"/>
    </junction>
    <junction id="ramp_in" type="dead_end" x="-250.00" y="-62.20" incLanes="" intLanes="" shape="-250.41,-60.65 -249.59,-63.75"/>

    <connection from="main_up" to="merge_zone" fromLane="0" toLane="1" via=":merge_0_0" dir="s" state="M"/>
    <connection from="main_up" to="merge_zone" fromLane="1" toLane="2" via=":merge_0_1" dir="s" state="M"/>
    <connection from="merge_zone" to="main_down" fromLane="1" toLane="0" via=":accel_end_0_0" dir="s" state="M"/>
    <connection from="merge_zone" to="main_down" fromLane="2" toLane="1" via=":accel_end_0_1" dir="s" state="M"/>
    <connection from="ramp" to="merge_zone" fromLane="0" toLane="0" via=":merge_2_0" dir="s" state="M"/>

    <connection from=":accel_end_0" to="main_down" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":accel_end_0" to="main_down" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":merge_0" to="merge_zone" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":merge_0" to="merge_zone" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":merge_2" to="merge_zone" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
