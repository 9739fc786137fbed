<?xml version="1.0" encoding="UTF-8"?>
<!-- sumo-merge: a two-lane highway with an on-ramp from the right and a 250 m acceleration lane -->
<nodes>
    <node id="start" x="0.0" y="0.0" type="priority"/>
    <node id="ramp_start" x="250.0" y="-90.0" type="priority"/>
    <node id="gore" x="600.0" y="0.0" type="priority"/>
    <node id="lane_drop" x="850.0" y="0.0" type="zipper"/>
    <node id="end" x="1800.0" y="0.0" type="priority"/>
</nodes>
