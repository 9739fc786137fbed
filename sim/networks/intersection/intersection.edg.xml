<?xml version="1.0" encoding="UTF-8"?>
<!-- urban arms at 50 km/h, one lane per direction; priority 2 (major) vs 1 (minor) -->
<edges>
    <edge id="s_in" from="south" to="centre" numLanes="1" speed="13.89" width="3.5" priority="2"/>
    <edge id="n_out" from="centre" to="north" numLanes="1" speed="13.89" width="3.5" priority="2"/>
    <edge id="n_in" from="north" to="centre" numLanes="1" speed="13.89" width="3.5" priority="2"/>
    <edge id="s_out" from="centre" to="south" numLanes="1" speed="13.89" width="3.5" priority="2"/>
    <edge id="w_in" from="west" to="centre" numLanes="1" speed="13.89" width="3.5" priority="1"/>
    <edge id="e_out" from="centre" to="east" numLanes="1" speed="13.89" width="3.5" priority="1"/>
    <edge id="e_in" from="east" to="centre" numLanes="1" speed="13.89" width="3.5" priority="1"/>
    <edge id="w_out" from="centre" to="west" numLanes="1" speed="13.89" width="3.5" priority="1"/>
</edges>
