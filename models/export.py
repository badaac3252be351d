"""Export a trained policy as a recurrent ONNX step graph with a model card (`shark-policy export`).

The graph is one control step of one pursuer network (models/policy.py `MambaPolicy.step`)
on the observation split into tokens — self (M, 6), evader (M, 9), teammates (M, 5, 4) with
a teammate mask (M, 5), real teammates first — and the explicit recurrent state (temporal
Mamba2 conv/SSM states, the ring buffer of the last L temporal features and its validity
mask). The batch axis M is dynamic; the five teammate slots with their mask let one graph
serve any team of 2–6 (the relational scan over tokens is unrolled, so its length is fixed).
The model card (models/model_card.py) goes into the graph's metadata_props.
"""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import torch
from torch import nn

from ..sim.motion import ACTION_BOUND
from ..sim.observation import EVADER_FIELDS, LAYOUT_FIELDS, SELF_FIELDS, TEAMMATE_FIELDS
from ..sim.world import MAX_PURSUERS, MIN_PURSUERS, WorldConfig
from .model_card import CARD_KEY, ModelCard
from .onnx_policy import OBS_INPUTS, OUTPUTS, STATE_NAMES
from .policy import MambaPolicy, TeamPolicy, load_policy

OPSET = 17


def observation_card(layout: str) -> dict:
    """The card's description of an observation layout (sim/observation.py)."""
    own, evader, mate = LAYOUT_FIELDS[layout]
    return {"layout": layout, "self": list(own), "evader": list(evader), "teammate": list(mate),
            "units": "SI (m, m/s), pool frame of docs/conventions.md"}


class StepGraph(nn.Module):
    """One control step of a MambaPolicy on tokens with a teammate mask: the exported function."""

    def __init__(self, net: MambaPolicy):
        super().__init__()
        self.net = net

    def forward(self, self_obs, evader_obs, teammates, teammate_mask, conv_state, ssm_state, window, valid):
        obs = torch.cat([self_obs, evader_obs, teammates.flatten(1)], dim=-1)
        return self.net.step(obs, conv_state, ssm_state, window, valid, teammate_mask=teammate_mask)


def policy_variant(net: MambaPolicy) -> str:
    c = net.config
    if c.backbone == "mlp":
        return "mlp"
    return {(True, True): "full", (False, True): "no_history", (True, False): "no_relation"}[
        (c.use_history, c.use_relation)]


def read_metadata(path: str | Path) -> dict:
    """Training config and code version stored with a policy file or training checkpoint."""
    data = torch.load(path, map_location="cpu", weights_only=False)
    return dict(data.get("metadata") or {"config": data.get("config", {})})


def build_card(team: TeamPolicy, world: WorldConfig, training: dict, evaluation: dict) -> ModelCard:
    net = team.nets[0]
    c = net.config
    sizes = list(range(MIN_PURSUERS, MAX_PURSUERS + 1)) if team.shared else [team.n_pursuers]
    return ModelCard(
        role="pursuer", variant=policy_variant(net), observation=observation_card(c.observation), team_sizes=sizes,
        dt=world.dt, alpha=c.alpha, eta=c.eta, history_length=c.window,
        motion_profile=world.pursuer_profile.to_dict(), world=world.to_dict(),
        training={"trained_team_size": team.n_pursuers, "shared": team.shared,
                  "policy_config": dataclasses.asdict(c), **training},
        evaluation=evaluation)


def export_network(net: MambaPolicy, card: ModelCard, out: str | Path, opset: int = OPSET) -> Path:
    """Write net's step graph with the card to `out`; checks it with onnx.checker."""
    if card.alpha != ACTION_BOUND:
        raise ValueError(f"policy α = {card.alpha} differs from the world's action bound {ACTION_BOUND}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    net = net.eval().float()
    m = 2
    k = MAX_PURSUERS - 1  # the token loop is unrolled: always K_max teammate slots, masked
    example = (torch.zeros(m, len(SELF_FIELDS)), torch.zeros(m, len(EVADER_FIELDS)),
               torch.zeros(m, k, len(TEAMMATE_FIELDS)), torch.ones(m, k, dtype=torch.bool), *net.init_state(m))
    dynamic = {name: {0: "batch"} for name in OBS_INPUTS + STATE_NAMES + OUTPUTS}
    with torch.no_grad(), warnings.catch_warnings():
        # The tracer notes the fixed token count (5 teammate slots) and the legacy exporter; both intended.
        warnings.simplefilter("ignore", category=torch.jit.TracerWarning)
        warnings.simplefilter("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message="Constant folding - Only steps=1")
        torch.onnx.export(StepGraph(net), example, str(out), input_names=list(OBS_INPUTS + STATE_NAMES),
                          output_names=list(OUTPUTS), dynamic_axes=dynamic, opset_version=opset, dynamo=False)
    write_card(out, card)
    return out


def write_card(path: str | Path, card: ModelCard,
               doc: str = "sharkswarm M2GRPO pursuer policy: one recurrent control step") -> None:
    """Put (or replace) the model card in a graph's metadata_props; onnx.checker must pass."""
    import onnx

    model = onnx.load(str(path))
    model.doc_string = doc
    kept = [p for p in model.metadata_props if p.key != CARD_KEY]
    del model.metadata_props[:]
    model.metadata_props.extend(kept)
    entry = model.metadata_props.add()
    entry.key, entry.value = CARD_KEY, card.to_json()
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(path))


def export_policy(checkpoint: str | Path, out: str | Path, pursuer_index: int = 0, eval_episodes: int = 100,
                  seed: int = 0) -> ModelCard:
    """Export a policy file or training checkpoint; the card's evaluation is measured on the graph itself."""
    from .evaluate import evaluate

    team = load_policy(checkpoint)
    if not 0 <= pursuer_index < len(team.nets):
        raise ValueError(f"pursuer index {pursuer_index} out of range: the policy has {len(team.nets)} network(s)")
    world = WorldConfig(n_pursuers=team.n_pursuers, observation=team.config.observation)
    meta = read_metadata(checkpoint)
    card = build_card(team, world, training=meta, evaluation={})
    export_network(team.nets[pursuer_index], card, out)
    if eval_episodes and team.shared:
        evaluation = {}
        for evader in ("heuristic", "random"):
            result, _ = evaluate(str(out), evader, world, episodes=eval_episodes, seed=seed)
            evaluation[evader] = {k: getattr(result, k) for k in
                                  ("episodes", "seed", "success_rate", "ci_low", "ci_high",
                                   "mean_steps_to_capture", "horizon_steps", "pursuers")}
        card = dataclasses.replace(card, evaluation=evaluation)
        write_card(out, card)
    return card
