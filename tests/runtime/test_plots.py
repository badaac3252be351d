"""render draws the paper's Fig. 7 circles: R_c around each pursuer, red ≤ R_c, yellow ≤ 0.5 m, held visibly."""

import numpy as np

from sharkswarm.comms import schemas
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.record.plots import ALERT_COLOURS, HOLD_S, _annotate, alert_level
from sharkswarm.hil.camera import true_calibration
from sharkswarm.runtime.nodes.tracking import mock_rig


def _pixels(image, colour) -> int:
    return int(np.all(image == np.array(colour, dtype=np.uint8), axis=-1).sum())


def _frame(calibration, stamp, d0, d1, held):
    """Evader 2 at (−1, 1); pursuer 0 d0 m to its right, pursuer 1 d1 m below it."""
    image = np.full((540, 960, 3), 128, np.uint8)
    tracks = schemas.Tracks(stamp, 0, (schemas.RobotPose(0, -1.0 + d0, 1.0, 0.0),
                                       schemas.RobotPose(1, -1.0, 1.0 - d1, 0.0), schemas.RobotPose(2, -1.0, 1.0, 0.0)))
    _annotate(image, tracks, calibration, 2, 0.3, held)
    return image


def test_each_pursuer_gets_its_circle_red_within_rc_yellow_within_half_a_metre_held():
    assert [alert_level(d, 0.3) for d in (0.2, 0.3, 0.4, 0.5, 0.6)] == [2, 2, 1, 1, 0]
    calibration = true_calibration(mock_rig(mock_config(2)))
    held = {}
    image = _frame(calibration, 1.0, 0.25, 0.45, held)  # pursuer 0 captures, pursuer 1 is close
    assert _pixels(image, ALERT_COLOURS[2]) > 50 and _pixels(image, ALERT_COLOURS[1]) > 50
    image = _frame(calibration, 1.0 + HOLD_S / 2, 1.5, 1.5, held)  # both far now: colours held
    assert _pixels(image, ALERT_COLOURS[2]) > 50 and _pixels(image, ALERT_COLOURS[1]) > 50
    image = _frame(calibration, 1.0 + 2 * HOLD_S, 1.5, 1.5, held)  # held no longer: two black circles
    assert _pixels(image, ALERT_COLOURS[2]) == 0 and _pixels(image, ALERT_COLOURS[1]) == 0
    assert _pixels(image, ALERT_COLOURS[0]) > 100
