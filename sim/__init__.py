"""The simulated pool: robot-shark motion, the pursuit–evasion game, evaders and heuristic pursuers.

Everything here is numpy-only (no torch) so that the pool computer's mock camera and
mock radio can use it. Conventions: docs/conventions.md.

Imports: the core (sharkswarm.fields) only; every other package builds on this one
(tests/test_architecture.py).
"""
