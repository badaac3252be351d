"""Pursuer agents share one batched step: the same commands alone or together, reset per episode."""

import numpy as np

from sharkswarm.comms import schemas
from sharkswarm.models.onnx_policy import OnnxPolicy
from sharkswarm.runtime.nodes.agents import PursuerAgent, PursuerBatch, make_agents
from sharkswarm.runtime.config import mock_config
from sharkswarm.runtime.nodes.team import Team


def _tracks(n_frames: int, n_robots: int, t0: float = 0.0, seed: int = 0) -> list[schemas.Tracks]:
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1.5, 1.5, (n_robots, 2))
    out = []
    for k in range(n_frames):
        poses = tuple(schemas.RobotPose(i, *(start[i] + 0.01 * k), 0.1 * i + 0.02 * k, 0.1, 0.05, True)
                      for i in range(n_robots))
        out.append(schemas.Tracks(t0 + 0.05 * k, k, poses))
    return out


def _commands(agents, stream):
    return [(c.robot_id, c.stamp, c.omega, c.offset) for t in stream for a in agents
            if (c := a.on_tracks(t)) is not None]


def test_agent_alone_gives_the_commands_of_the_team_run(policy_path):
    config = mock_config(3, policy={"pursuer": str(policy_path)})
    policy = OnnxPolicy(policy_path)
    team = Team.from_config(config, policy.card.dt)
    stream = _tracks(40, 4)
    together = _commands(make_agents(team, policy, config.evader_policy()), stream)
    alone = _commands([PursuerAgent(team, 1, PursuerBatch(team, policy))], stream)
    assert len(alone) == 4 and alone == [c for c in together if c[0] == 1]  # ticks every dt = 0.5 s
    assert len({c[2] for c in together if c[0] != 3}) > 3  # the pursuers' commands differ


def test_batch_restarts_the_recurrent_state_each_episode_and_refuses_old_ticks(policy_path):
    config = mock_config(2, policy={"pursuer": str(policy_path)})
    policy = OnnxPolicy(policy_path)
    team = Team.from_config(config, policy.card.dt)
    agents = make_agents(team, policy, config.evader_policy())
    first = _commands(agents, _tracks(30, 3))
    for a in agents:
        a.reset(1)
    again = _commands(agents, _tracks(30, 3, t0=10.0))  # same poses, later stamps: a new episode
    assert [c[2:] for c in again] == [c[2:] for c in first]
    batch = agents[0].batch
    pos, vel, heading = np.zeros((1, 3, 2)), np.zeros((1, 3, 2)), np.zeros((1, 3))
    assert batch.step(agents[0].episodes, 5.0, pos, vel, heading) is None  # older than the kept ticks
    for a in agents:
        a.reset(2)
    same_stamps = _commands(agents, _tracks(30, 3, t0=10.0))  # a new episode starting where the last ended
    assert [c[2:] for c in same_stamps] == [c[2:] for c in first]  # not the last episode's cached actions


def test_the_evader_agent_acts_as_its_policy_does_in_the_simulated_world(policy_path):
    """The evader agent's world is the tracks' (agents.TrackedWorld): its command for a frame is the one
    the same policy gives in a simulated world holding those poses."""
    from sharkswarm.sim.evaders import make_evader
    from sharkswarm.sim.motion import action_to_command
    from sharkswarm.sim.world import PoolWorld

    config = mock_config(2, policy={"pursuer": str(policy_path)})
    team = Team.from_config(config, 0.5)
    world = PoolWorld(team.world, batch_size=1)
    world.reset(np.array([3], dtype=np.uint64))
    s = world.state
    tracks = schemas.Tracks(0.0, 0, tuple(schemas.RobotPose(i, *s.pos[0, i], s.heading[0, i], *s.vel[0, i], True)
                                          for i in team.ids))
    agent = make_agents(team, OnnxPolicy(policy_path), config.evader_policy())[-1]
    agent.reset(seed=3)
    cmd = agent.on_tracks(tracks)
    policy = make_evader(config.policy.evader)
    policy.reset(1, np.array([3], dtype=np.uint64), team.world)
    expected = action_to_command(policy.act(world)[0], team.profile(2).max_frequency, team.profile(2).max_offset)
    assert cmd is not None and np.allclose((cmd.omega, cmd.offset), expected, atol=1e-5)
