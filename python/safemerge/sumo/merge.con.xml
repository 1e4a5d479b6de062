<?xml version="1.0" encoding="UTF-8"?>
<!-- The main lanes run through; the ramp feeds the acceleration lane (merge_zone_0), which has no
     successor: a vehicle on it must change to the main road before x = 250. -->
<connections>
    <connection from="main_up"    to="merge_zone" fromLane="0" toLane="1"/>
    <connection from="main_up"    to="merge_zone" fromLane="1" toLane="2"/>
    <connection from="ramp"       to="merge_zone" fromLane="0" toLane="0"/>
    <connection from="merge_zone" to="main_down"  fromLane="1" toLane="0"/>
    <connection from="merge_zone" to="main_down"  fromLane="2" toLane="1"/>
</connections>
