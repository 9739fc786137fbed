<?xml version="1.0" encoding="UTF-8"?>
<!-- three lanes at 120 km/h; lane 0 is the rightmost -->
<edges>
    <edge id="main" from="start" to="end" numLanes="3" speed="33.33" width="3.6"/>
</edges>
