"""Per-step timings of taskqp against pink, mink and the native floor (``python -m benchmarks``).

``benchmarks.run.main(argv)`` is the entry point (``taskqp bench`` and ``make bench`` call it).
"""
