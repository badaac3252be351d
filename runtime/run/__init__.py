"""Running the nodes: how each is built from its config sections (wiring), all of them in one process
(session), the run loop on a pool (episodes; the mock pool is sharkswarm.hil's, the real one live), one
node alone for a split deployment (standalone), and the latency bench.

Imports: runtime.config, runtime.nodes, runtime.record and every lower package.
"""
