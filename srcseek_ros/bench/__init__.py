"""
``bench``: the project's benchmark - paper table, limits, compute cost, sensitivity.

Entry point :func:`srcseek_ros.bench.cli.main` (``python -m srcseek_ros bench``).
"""
