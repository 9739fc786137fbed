<?xml version="1.0" encoding="UTF-8"?>
<!-- acc_0 is the acceleration lane: ramp traffic enters it and must merge before lane_drop -->
<connections>
    <connection from="ramp" to="acc" fromLane="0" toLane="0"/>
    <connection from="up" to="acc" fromLane="0" toLane="1"/>
    <connection from="up" to="acc" fromLane="1" toLane="2"/>
    <connection from="acc" to="down" fromLane="0" toLane="0"/>
    <connection from="acc" to="down" fromLane="1" toLane="0"/>
    <connection from="acc" to="down" fromLane="2" toLane="1"/>
</connections>
