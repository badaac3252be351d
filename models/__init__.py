"""sharkswarm.models: the pursuer policies, MAGRPO and DDPG training, evaluation and ONNX export.

Imports: sim and the core. Training (torch) is the train extra; evaluation and the exported graphs
run on the base install (tests/test_architecture.py, tests/test_packaging.py).
"""
