"""sharkswarm: cooperative pursuit for robot sharks (M2GRPO), from training to the pool.

The core (fields: the config scheme, version, cli) imports none of the subpackages.
"""

__version__ = "0.1.0"
