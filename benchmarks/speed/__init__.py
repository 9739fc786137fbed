"""Speed benchmarks: ``python -m benchmarks.speed TARGET``, each target a module with its command in its docstring.

Each measures its baseline in the same run, repeats, and reports medians. Imports anything
below it; nothing imports it.
"""
