"""sharkswarm: cooperative pursuit for robot sharks (M2GRPO), from training to the pool."""

__version__ = "0.1.0"
