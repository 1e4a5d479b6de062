<?xml version="1.0" encoding="UTF-8"?>
<!-- main_up and main_down: the two-lane main road; merge_zone: the main road plus the
     acceleration lane (lane 0); ramp: one lane at 15 degrees to the main road that turns parallel
     to it 30 m before the merge point, on the acceleration lane's centre line (y = -3.2). -->
<edges>
    <edge id="main_up"    from="main_in"   to="merge"     numLanes="2" speed="33.33" priority="3"/>
    <edge id="merge_zone" from="merge"     to="accel_end" numLanes="3" speed="33.33" priority="3"/>
    <edge id="main_down"  from="accel_end" to="main_out"  numLanes="2" speed="33.33" priority="3"/>
    <edge id="ramp"       from="ramp_in"   to="merge"     numLanes="1" speed="25.0"  priority="1"
          spreadType="center" shape="-250.0,-62.2 -30.0,-3.2 0.0,-3.2"/>
</edges>
