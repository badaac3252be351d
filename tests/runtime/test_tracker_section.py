"""[tracker] in the pool TOML: vision TrackerConfig fields, validated naming the field."""

import pytest

from sharkswarm.runtime.config import ConfigError, RuntimeConfig, load_config, mock_config
from sharkswarm.runtime.nodes.tracking import Tracker

ROBOTS = [{"id": 0, "role": "pursuer"}, {"id": 1, "role": "pursuer"}, {"id": 2, "role": "evader"}]


def test_tracker_table_sets_the_trackers_settings_and_round_trips(tmp_path):
    config = mock_config(2, tracker={"gate_chi2": 20.0, "reacquire_after": 2, "corner_refinement": "subpix"},
                         pool={"half_size": 1.5}, safety={"geofence_m": 1.65})
    path = tmp_path / "pool.toml"
    path.write_text(config.to_toml())
    assert "[tracker]" in path.read_text() and load_config(path) == config
    tracker = Tracker.from_config(config).tracker.config
    assert (tracker.gate_chi2, tracker.reacquire_after, tracker.corner_refinement) == (20.0, 2, "subpix")
    # unless set, the walls are the pool's and the tail beat the profiles' highest CPG frequency
    assert tracker.pool_half_size_m == 1.5 and tracker.tail_beat_hz == 2.0
    assert mock_config(2, tracker={"pool_half_size_m": 1.6}).tracker_config().pool_half_size_m == 1.6


@pytest.mark.parametrize("table, message", [
    ({"gate": 16.0}, "tracker: unknown key(s) ['gate']"),
    ({"gate_chi2": "16"}, "tracker.gate_chi2: expected a number"),
    ({"reacquire_after": 2.5}, "tracker.reacquire_after: expected an integer"),
    ({"gate_chi2": -1.0}, "tracker.gate_chi2: must be > 0, got -1.0"),
    ({"full_search_period": 0}, "tracker.full_search_period: must be >= 1, got 0"),
    ({"corner_refinement": "best"}, "tracker.corner_refinement: must be one of"),
    ({"tail_beat_hz": 0.1}, "tracker: tail_beat_hz: 0.1 is below tail_beat_min_hz"),
])
def test_bad_tracker_settings_name_the_field(table, message):
    with pytest.raises(ConfigError) as err:
        RuntimeConfig.from_dict({"robots": ROBOTS, "tracker": table})
    assert message in str(err.value)
