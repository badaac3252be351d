"""Benchmark and maintenance scripts (run as `python -m sharkswarm.tools.NAME` or `python tools/NAME.py`)."""
