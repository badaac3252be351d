"""The mock pool: the simulated world behind a mock radio (pty + simulated firmware) and a mock camera.

A pool of the run loop (runtime/run/episodes.py `Pool`), as the real pool (runtime/run/live.py) is:
its camera source renders the simulated world, its radio port is the pty whose far end is every
robot's simulated firmware. Time is simulated: `step()` advances the world one camera frame
period through SimulatedPool.step on its ManualClock (servicing the radio first), and the
camera renders the world at that time. Nothing else of the runtime is mocked.
"""

from __future__ import annotations

from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.sim.world import WorldConfig
from sharkswarm.vision import Frame, MarkerConfig

from .camera import CameraRig, MockCamera
from .firmware import SimulatedPool
from .radio import FaultModel, MockRadio


class MockPool:
    """SimulatedPool + MockRadio + MockCamera for a team; robots are simulated by robot id order
    (ids 0…R−1: pursuers first, the evader last)."""

    simulated = True

    def __init__(self, world: WorldConfig, rig: CameraRig, markers: MarkerConfig, fps: float, seed: int = 0,
                 noise_std: float = 0.0, blur_sigma_px: float = 0.5, failsafe_timeout: float = 1.0,
                 repeat_period: float = 0.1, faults: FaultModel = FaultModel()):
        self.fps, self.frame_period, self.repeat_period = fps, 1.0 / fps, repeat_period
        self.pool = SimulatedPool(world, seed=seed, failsafe_timeout=failsafe_timeout)
        self.radio = MockRadio(self.pool, faults, seed=seed)
        self.camera = MockCamera(self.pool.world, rig, markers, fps=fps, noise_std=noise_std,
                                 blur_sigma_px=blur_sigma_px, color=False, seed=seed, clock=lambda: self.time)
        self.frames = 0
        self._shown = False  # a frame of the current period has been read

    @property
    def time(self) -> float:
        """Simulated time (s) since the pool was made; camera timestamps use it."""
        return self.frames * self.frame_period

    @property
    def world(self):
        return self.pool.world

    @property
    def ground_truth_captured(self) -> bool:
        """The simulated world's own capture: the mock's ground truth, for scoring. The episode ends on the
        supervisor's CAPTURE, as in the pool (the world stops its robots at its own capture: sim/world.py)."""
        return bool(self.pool.world.captured[0])

    def clock(self) -> float:
        return self.time

    def open_link(self) -> SerialLink:
        """The host's serial link on the mock radio's pty, with the simulated robots' RF keys; its timestamps,
        repeats and telemetry ages run on the simulated clock the robots run on."""
        return SerialLink(self.radio.port, self.pool.keys, repeat_period=self.repeat_period,
                          wall=self.pool.host_wall, monotonic=self.pool.clock.now).start()

    def reset(self, seed: int) -> None:
        """New seeded initial state (every pursuer ≥ min_start_distance from the evader). A period whose
        frame was shown is run out first: the firmware takes what the radio sent until now (the last
        commands, the STOPs), and the new episode's first camera stamp is not the last one's — stamps
        are how the lockstep and the agents' ticks tell frames apart."""
        if self._shown:
            self.step()
        with self.pool.lock:
            self.pool.world.reset(seed)

    def read(self) -> Frame:
        self._shown = True
        return self.camera.read()

    def step(self) -> None:
        """One frame period: radio serviced, firmware failsafes run, world advanced."""
        self.pool.step(self.frame_period)
        self.frames += 1
        self._shown = False

    def close(self) -> None:
        self.radio.close()
