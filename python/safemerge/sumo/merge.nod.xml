<?xml version="1.0" encoding="UTF-8"?>
<!-- An on-ramp merge. x runs along the main road (east); y = 0 is the centre line of the main
     road's right lane (lane width 3.2 m, SUMO's default). The edges' reference lines run along
     the main road's left border (y = 4.8), and lanes spread to their right. The ramp joins at
     x = 0 (the merge point), where the acceleration lane starts; it ends at x = 250. -->
<nodes>
    <node id="main_in"   x="-600.0" y="4.8"/>
    <node id="merge"     x="0.0"    y="4.8" type="priority"/>
    <node id="accel_end" x="250.0"  y="4.8" type="priority"/>
    <node id="main_out"  x="700.0"  y="4.8"/>
    <node id="ramp_in"   x="-250.0" y="-62.2"/>
</nodes>
