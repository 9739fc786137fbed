<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="up" from="start" to="gore" numLanes="2" speed="33.33" width="3.6" spreadType="right"/>
    <edge id="ramp" from="ramp_start" to="gore" numLanes="1" speed="22.22" width="3.6"/>
    <edge id="acc" from="gore" to="lane_drop" numLanes="3" speed="33.33" width="3.6" spreadType="right"/>
    <edge id="down" from="lane_drop" to="end" numLanes="2" speed="33.33" width="3.6" spreadType="right"/>
</edges>
