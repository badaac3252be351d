"""sharkswarm.hil: the mock hardware, one backend behind the interfaces of the real one.

- camera: the mock overhead camera, a vision `FrameSource` rendering the simulated pool (`MockCamera`, `CameraRig`)
- firmware, clock: every robot's simulated firmware over the simulated world (`SimulatedPool`)
- radio: the pty whose far end is that firmware, opened by comms' `SerialLink` as a real port is (`MockRadio`)
- pool: camera + radio + world as the run loop's pool (`MockPool`), beside the real pool of runtime/run/live.py

The runtime drives either pool through the same interface and never knows which.
Imports: sim, vision, calibration, comms and the core; never runtime (tests/test_architecture.py).
"""
