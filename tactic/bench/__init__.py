"""Timing benchmarks behind ``tactic bench``; each returns a JSON-ready dict.

Figures are medians over repeats (milliseconds unless a key says otherwise), measured on
whatever machine runs them; :func:`machine` describes it. :func:`median_ms` is the one timer
used by every benchmark, and :func:`timed` the one stamp used inside library code.
"""

from tactic.bench.timing import machine, median_ms, timed

__all__ = ["machine", "median_ms", "timed"]
