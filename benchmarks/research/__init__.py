"""One-off research scripts whose results are recorded in results/: kept runnable, not part of the library.

Each has its command in its docstring. Nothing imports them.
"""
