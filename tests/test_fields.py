"""sharkswarm/fields.py, the one key/type validation of the config tables, in each module that uses it."""

import subprocess
import sys
from dataclasses import dataclass, field
from typing import Annotated

import pytest

from sharkswarm.fields import NonEmpty, Probability, Range, Rule, check, check_keys, from_table


def _runtime(data):
    from sharkswarm.runtime.config import RuntimeConfig

    robots = [{"id": 0, "role": "pursuer"}, {"id": 1, "role": "pursuer"}, {"id": 2, "role": "evader"}]
    return RuntimeConfig.from_dict({"robots": robots, **data})


def _motion(data):
    from sharkswarm.sim.motion import MotionProfile

    return MotionProfile.from_dict(data)


def _world(data):
    from sharkswarm.sim.world import WorldConfig

    return WorldConfig.from_dict(data)


def _bus(data):
    from sharkswarm.comms.bus import BusConfig

    return BusConfig.from_dict(data)


def _training(data):
    pytest.importorskip("torch")
    from sharkswarm.models.magrpo import make_config

    return make_config("tiny", overrides=[f"{k}={v}" for k, v in data.items()])


@pytest.mark.parametrize("build, misspelt, message", [
    (_runtime, {"safety": {"geofence": 2.5}}, "safety: unknown key(s) ['geofence'] (did you mean 'geofence_m'?)"),
    (_motion, {"max_sped": 0.2}, "motion profile: unknown key(s) ['max_sped'] (did you mean 'max_speed'?)"),
    (_world, {"horizn": 20}, "world config: unknown key(s) ['horizn'] (did you mean 'horizon'?)"),
    (_world, {"evader_profile": {"yaw_tua": 0.2}},
     "world config.evader_profile: unknown key(s) ['yaw_tua'] (did you mean 'yaw_tau'?)"),
    (_bus, {"conect": ["tcp/127.0.0.1:7447"]}, "bus: unknown key(s) ['conect'] (did you mean 'connect'?)"),
    (_training, {"group_sise": 4}, "training config: unknown key(s) ['group_sise'] (did you mean 'group_size'?)"),
    (_training, {"policy.windw": 4}, "policy: unknown key(s) ['windw'] (did you mean 'window'?)"),
], ids=["runtime", "motion", "world", "world-nested", "bus", "training", "training-policy"])
def test_a_misspelt_key_is_named_with_the_key_it_was_meant_to_be(build, misspelt, message):
    with pytest.raises(ValueError) as err:
        build(misspelt)
    assert message in str(err.value)


@pytest.mark.parametrize("build, bad, message", [
    (_motion, {"max_speed": "fast"}, "motion profile.max_speed: expected a number, got str 'fast'"),
    (_world, {"n_pursuers": 2.5}, "world config.n_pursuers: expected an integer, got float 2.5"),
    (_world, {"horizon": True}, "world config.horizon: expected an integer, got bool True"),
    (_bus, {"listen": "tcp/127.0.0.1:7447"}, "bus.listen: expected an array, got str"),
    (_bus, {"lease": float("nan")}, "bus.lease: must be a finite number"),
])
def test_a_value_of_the_wrong_type_is_named(build, bad, message):
    with pytest.raises(ValueError) as err:
        build(bad)
    assert message in str(err.value)


def _evader_training(items):
    pytest.importorskip("torch")
    from sharkswarm.models.ddpg_evader import make_evader_config

    return make_evader_config(items)


def _training_items(items):
    pytest.importorskip("torch")
    from sharkswarm.models.magrpo import make_config

    return make_config("tiny", overrides=items)


def _runtime_items(items):
    from sharkswarm.runtime.config import mock_config

    return mock_config(2, items)


@pytest.mark.parametrize("build, items, message", [
    (_training_items, ["lr=abc"], "training config.lr: expected a number, got 'abc'"),
    (_training_items, ["epochs=two"], "training config.epochs: expected an integer, got 'two'"),
    (_training_items, ["epochs=0"], "training config.epochs: must be >= 1, got 0"),
    (_training_items, ["anneal_lr=yes"], "training config.anneal_lr: expected true or false, got 'yes'"),
    (_training_items, ["advantage=team"], "training config.advantage: must be one of 'env', 'agent', got 'team'"),
    (_training_items, ["clip=1.5"], "training config.clip: must be > 0 and < 1, got 1.5"),
    (_training_items, ["policy.window=wide"], "training config.policy.window: expected an integer, got 'wide'"),
    (_training_items, ["policy=3"], "training config.policy: is a table"),
    (_training_items, ["lr.x=3"], "training config.lr: is not a table"),
    (_evader_training, ["gamma=high"], "evader training config.gamma: expected a number, got 'high'"),
    (_evader_training, ["steps=1.5"], "evader training config.steps: expected an integer, got '1.5'"),
    (_evader_training, ["tau=0"], "evader training config.tau: must be > 0 and <= 1, got 0.0"),
    (_runtime_items, ["run.episodes=many"], "run.episodes: expected an integer, got 'many'"),
    (_runtime_items, ["camera.fps=-5"], "camera.fps: must be > 0, got -5.0"),
    (_runtime_items, ["safety.geofence=2"], "safety: unknown key(s) ['geofence'] (did you mean 'geofence_m'?)"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_a_bad_override_names_the_field_and_the_expected_type(build, items, message):
    with pytest.raises(ValueError) as err:
        build(items)
    assert message in str(err.value)


def test_a_list_field_takes_one_name_a_comma_list_or_a_json_array():
    """`eval_evaders=heuristic` is the one-element list, not its characters."""
    assert _training_items(["eval_evaders=heuristic"]).eval_evaders == ["heuristic"]
    assert _training_items(["eval_evaders=heuristic,random"]).eval_evaders == ["heuristic", "random"]
    assert _training_items(['eval_evaders=["learned"]']).eval_evaders == ["learned"]
    with pytest.raises(ValueError, match="unknown evader 'heuristc'"):
        _training_items(["eval_evaders=heuristc"])


def test_overrides_reach_nested_and_plain_tables():
    config = _runtime_items(["run.lockstep_timeout_s=2", "tracker.gate_chi2=20", "safety.max_omega_hz=none"])
    assert config.run.lockstep_timeout_s == 2.0 and config.tracker_config().gate_chi2 == 20
    assert config.safety.max_omega_hz is None
    training = _training_items(["policy.observation=ego-v2", "init_policy=", "seed=7"])
    assert (training.policy.observation, training.init_policy, training.seed) == ("ego-v2", "", 7)


def test_direct_construction_is_checked_by_the_same_scheme():
    pytest.importorskip("torch")
    from sharkswarm.models.magrpo import TrainConfig

    with pytest.raises(ValueError, match="training config.lr: must be > 0, got -1"):
        TrainConfig(lr=-1)
    assert TrainConfig(policy={"window": 4}).policy.window == 4  # a checkpoint's saved table


def test_tables_round_trip_and_nested_tables_are_built():
    from sharkswarm.sim.motion import MotionProfile
    from sharkswarm.sim.world import WorldConfig

    world = WorldConfig(n_pursuers=4, horizon=25, evader_profile=MotionProfile(max_speed=0.25))
    assert WorldConfig.from_dict(world.to_dict()) == world
    assert WorldConfig.from_dict({"half_size": 2}).half_size == 2.0  # an integer is a number


def test_the_callers_error_type_and_hidden_fields():
    from dataclasses import dataclass

    class Refused(ValueError):
        pass

    @dataclass(frozen=True)
    class Section:
        rate: float = 1.0
        origin: str = ""  # set by code

    assert from_table(Section, {"origin": "x"}, "s", Refused, hidden=("origin",)) == Section(1.0, "x")
    with pytest.raises(Refused, match=r"s: unknown key\(s\) \['rat', 'zzz'\] \(did you mean 'rate' for 'rat'\?\); "
                                      r"known: \['rate'\]$"):
        check_keys({"rat": 2, "zzz": 3}, Section, "s", Refused, hidden=("origin",))
    with pytest.raises(Refused, match="s: expected a table, got list"):
        from_table(Section, [], "s", Refused)

    @dataclass(frozen=True)
    class Joined:
        low: float = 0.0
        high: float = 1.0

        def __post_init__(self):
            if self.low > self.high:
                raise ValueError(f"low: {self.low} is above high {self.high}")

    with pytest.raises(Refused, match="^s: low: 2.0 is above high 1.0$"):  # a rule joining fields, as the caller's error
        from_table(Joined, {"low": 2}, "s", Refused)


@dataclass(frozen=True)
class _Rules:
    rate: Probability = 0.5
    speed: Annotated[float, Range(gt=0, le=5, why="a robot shark")] = 1.0
    name: Annotated[str, Rule(str.isidentifier, "a Python name")] = "pool"
    names: Annotated[list[str], NonEmpty] = field(default_factory=lambda: ["a"])

    def __post_init__(self):
        check(self, "rules")


@pytest.mark.parametrize("bad, message", [
    ({"rate": 1.5}, "rules.rate: must be in 0–1, got 1.5"),
    ({"speed": 40}, "rules.speed: must be > 0 and <= 5 (a robot shark), got 40.0"),
    ({"name": "two words"}, "rules.name: must be a Python name, got 'two words'"),
    ({"names": []}, "rules.names: must be non-empty, got []"),
])
def test_a_probability_a_range_with_its_reason_and_a_rule(bad, message):
    assert _Rules(rate=1, speed=5).rate == 1.0  # the bounds are inside, an integer is a number
    with pytest.raises(ValueError) as err:
        _Rules(**bad)
    assert str(err.value) == message


def test_the_validation_is_light_enough_for_the_pool_computer():
    code = ("import sys, sharkswarm.fields; heavy = {'numpy', 'torch', 'zenoh', 'pydantic', 'msgspec'} & "
            "{m.split('.')[0] for m in sys.modules}; assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)
