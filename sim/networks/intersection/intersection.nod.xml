<?xml version="1.0" encoding="UTF-8"?>
<!-- sumo-intersection: a four-arm priority junction; the north-south road has the right of way -->
<nodes>
    <node id="centre" x="0.0" y="0.0" type="priority"/>
    <node id="south" x="0.0" y="-150.0" type="dead_end"/>
    <node id="north" x="0.0" y="150.0" type="dead_end"/>
    <node id="west" x="-150.0" y="0.0" type="dead_end"/>
    <node id="east" x="150.0" y="0.0" type="dead_end"/>
</nodes>
