"""sharkswarm.runtime: `shark-runtime`, the pool operator's program.

Sub-packages in the order of the flow; each imports only the ones before it (tests/test_architecture.py):

    config   the pool TOML (one section per concern), read by all of them
    nodes    the nodes' logic (tracker, agents, radio bridge, supervisor) and their bus adapters
    record   the run folder: recording, replay, plots, the Foxglove view
    run      the wiring of the nodes, the run loop on a pool, the real pool, one node alone, the bench
    shell    the operator's shell: the command line, the status display, keys and bus certificates

Imports: every other package (the top layer).
"""
