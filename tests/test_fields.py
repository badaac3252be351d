"""sharkswarm/fields.py, the one key/type validation of the config tables, in each module that uses it."""

import subprocess
import sys

import pytest

from sharkswarm.fields import check_keys, from_table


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


def test_the_validation_is_light_enough_for_the_pool_computer():
    code = ("import sys, sharkswarm.fields; heavy = {'numpy', 'torch', 'zenoh', 'pydantic', 'msgspec'} & "
            "{m.split('.')[0] for m in sys.modules}; assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)
