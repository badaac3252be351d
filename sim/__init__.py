"""The simulated pool: robot-shark motion, the pursuit–evasion game, evaders and heuristic pursuers.

Everything here is numpy-only (no torch) so that the pool computer's mock camera and
mock radio can use it. Conventions: docs/conventions.md.
"""
