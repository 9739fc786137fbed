"""The closed loop: the agent protocol, one episode or branch and its rollout, worker pools and the episode store.

This is the library that `prefcvae bench` and `prefcvae study` call. It imports ``common``,
``predictor``, ``planner``, ``sim`` and :mod:`benchmarks.metrics`; the study and the CLIs import it,
never the other way round.
"""
