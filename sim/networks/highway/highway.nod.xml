<?xml version="1.0" encoding="UTF-8"?>
<!-- sumo-highway: one straight 2.5 km carriageway -->
<nodes>
    <node id="start" x="0.0" y="0.0" type="priority"/>
    <node id="end" x="2500.0" y="0.0" type="priority"/>
</nodes>
