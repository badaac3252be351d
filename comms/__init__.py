"""sharkswarm.comms: the pool's communication.

- bus: the Zenoh session, key expressions and liveliness (`Bus`, `BusConfig`, `Keys`)
- schemas: versioned bus messages (`Tracks`, `Command`, `RobotTelemetry`, `Event`)
- bus_security: the secured bus's CA, node certificates and router ACL (`write_security`)
- frame: the RF frame codec of docs/rf-protocol.md (`encode`, `decode`, `StreamDecoder`)
- signing: RF keys, timestamps and the receiver's checks, freshness included (`Keyring`, `FrameGuard`)
- serial_link: the host's radio port on pyserial (`SerialLink`)
- vectors: the shared RF test vectors (comms/firmware/rf_vectors.json)

Imports: the core only (the mock radio and firmware are sharkswarm.hil's); never hil or runtime
(tests/test_architecture.py).
"""
