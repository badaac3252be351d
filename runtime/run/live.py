"""The real pool for `shark-runtime run --config pool.toml`: the configured camera and serial radio.

`LivePool` is the run loop's pool (runtime/run/episodes.py `Run`, the same loop as `--mock`'s):
one trial per start, in which the tracker tracks every frame of the camera source in the
calling thread (paced to the frames' timestamps with `run.realtime`, for a recorded video),
the agents step on the camera stamps and the radio bridge writes their commands to the
serial port; nothing waits for the robots (no lockstep). The trial ends on a tracked capture,
after `pool.horizon_s` of camera time, when the source ends, or on E-stop; closing stops
every robot. Nodes started elsewhere (`shark-runtime node …`) can join the hub's endpoints.

It refuses to start when the radio port does not open within `radio.connect_timeout_s`
(`without_radio=True`, `run --without-radio`, runs anyway), and a trial during which the port
failed says so in its outcome and in summary.json.
"""

from __future__ import annotations

import time
from pathlib import Path

from sharkswarm.calibration import CalibrationError
from sharkswarm.calibration.pool import check_calibration
from sharkswarm.comms.serial_link import SerialLink
from sharkswarm.comms.signing import KeyFileError, Keyring
from sharkswarm.vision import Frame, open_source

from ..config import ConfigError, RuntimeConfig
from ..nodes.tracking import load_calibration, marker_config


HOST_STATE = "host-rf-state.json"  # the host's reserved RF timestamps, next to the keys


def radio_keys_dir(config: RuntimeConfig) -> Path:
    return config.path(config.radio.keys)


def open_radio_link(config: RuntimeConfig) -> SerialLink:
    """The host's signed serial link to the pool's robots, with the keys and state of radio.keys."""
    folder = radio_keys_dir(config)
    try:
        keys = Keyring.load(folder)
    except KeyFileError as err:
        raise ConfigError(f"radio.keys: {err}") from None
    missing = sorted({r.address for r in config.robots} - set(keys.robot_ids))
    if missing:
        raise ConfigError(f"radio.keys: {folder} has no key for radio address(es) {missing}; "
                          "run `shark-runtime keys init --force` and load the new keys into every robot")
    return SerialLink(config.radio_url(), keys, repeat_period=config.radio.repeat_period,
                      state_path=folder / HOST_STATE)


class RadioLinkError(ConfigError):
    """The radio port cannot be opened: the robots would not hear a single command."""


def open_radio(config: RuntimeConfig, without_radio: bool = False) -> SerialLink:
    """The started serial link; RadioLinkError if its port does not open within radio.connect_timeout_s
    (unless `without_radio`)."""
    link = open_radio_link(config).start()
    if not link.wait_connected(config.radio.connect_timeout_s) and not without_radio:
        link.close()
        raise RadioLinkError(f"radio.port: cannot open {config.radio_url()} within "
                             f"{config.radio.connect_timeout_s:g} s; no robot would hear a command "
                             "(fix the port, or run with --without-radio to run anyway)")
    return link


def check_camera_calibration(config: RuntimeConfig) -> dict[int, float]:
    """ConfigError unless the camera's first frames see the reference markers where camera.calibration puts
    them (calibration/pool.py `check_calibration`: another camera's calibration, or a camera that moved);
    the per-marker RMS errors (px) otherwise. Reads the source through its own opening of it."""
    source = open_source(config.camera_spec(), fps=config.camera.fps)
    try:
        return check_calibration(source, load_calibration(config), marker_config(config),
                                 what=f"camera.source {config.camera.source!r}")
    except CalibrationError as err:
        raise ConfigError(f"camera.calibration: {err}") from None
    finally:
        source.close()


class LivePool:
    """The real pool as the run loop's `Pool` (runtime/run/episodes.py): the configured camera source and
    the serial radio. Nothing is simulated: the robots move by themselves, `step()` does nothing, and
    camera time is the last frame's timestamp."""

    simulated = False
    ground_truth_captured = False  # the real pool has none

    def __init__(self, config: RuntimeConfig, without_radio: bool = False):
        if config.is_mock:
            raise ConfigError("camera.source: a live run needs a camera (use --mock for the mock pool)")
        self.config, self.without_radio = config, without_radio
        check_camera_calibration(config)
        self.source = open_source(config.camera_spec(), fps=config.camera.fps)
        self.fps = getattr(self.source, "fps", config.camera.fps)
        self.time = 0.0

    def open_link(self) -> SerialLink:
        return open_radio(self.config, self.without_radio)

    def clock(self) -> float:
        return time.monotonic()

    def read(self) -> Frame | None:
        frame = self.source.read()
        if frame is not None:
            self.time = frame.timestamp
        return frame

    def reset(self, seed: int) -> None:
        """Nothing to do: the operator has placed the robots for the trial."""

    def step(self) -> None:
        """Nothing to do: the real pool moves by itself."""

    def close(self) -> None:
        self.source.close()
