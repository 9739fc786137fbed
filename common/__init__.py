"""The small bottom package: what every part of the project must agree on.

``errors`` (the one error type), ``timegrid`` (the 10 Hz sim / 2 Hz prediction / 5 Hz plan
grid), ``modes`` (the prediction modes), ``kinematics`` (the vehicle model, IDM, pure
pursuit), ``geometry`` (vehicle boxes), ``atomic`` (crash-safe writes), ``labels`` (the
AgentFormer-style label format), ``raster`` (map rasters, and lanes drawn into one), ``checks`` (input checks that raise ``InputError``) and
``cli`` (the one-line-error command runner). It imports nothing of the project:
``predictor``, ``planner`` and ``sim`` import only this package (and their own libraries),
and ``benchmarks`` sits on top of all of them.
"""
