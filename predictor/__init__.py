"""Everything learned: trajectory data -> model -> training -> evaluation -> the Predictor.

``data`` (label files, map patches, windows, the Dataset), ``model`` (beta-AgentFormer, the MLP
reference), ``prefcvae`` (the preference loss), ``config`` and ``training``, ``evaluate`` with
``scoring``, ``coverage``, ``metrics`` and ``figures``, ``api`` (the ``Predictor`` the closed
loop calls) and ``style`` (driver-style beliefs), ``checkpoint`` (safe reading and writing), and
``cli`` (the `prefcvae train | evaluate | data stats | data nuscenes` commands). It imports
only ``common`` and its own modules; ``benchmarks`` and users' code import it, and ``planner``
and ``sim`` never do.
"""
