"""Export trained policies as ONNX graphs with a model card: the pursuer's recurrent step
(`shark-policy export`) and the learned evader's actor (`shark-policy export-evader`).

The pursuer's graph is one control step of one pursuer network, traced from the network's own
`MambaPolicy.step` (models/policy.py): the same code trains, evaluates and runs in the pool, so
there is no second implementation to keep equal. Its inputs are the observation split into
tokens — self (M, 6), evader (M, 9), teammates (M, 5, 4) with a teammate mask (M, 5), real
teammates first — and one flat recurrent state row per pursuer (M, S), zeros at an episode's
start: the parts of `MambaPolicy.init_state` flattened in order (`PolicyStep`, the card's
`interface`). The batch axis M is the only dynamic one; the tracer's flatten and unflatten
become single Reshapes to constant shapes (`_batch_first_reshapes`). The weight-only products
the step reads (`MambaPolicy._folded`) are formed once before tracing and stored as constants.

The model card (models/model_card.py) goes into the graph's metadata_props; it specifies the
observation completely, with a worked example computed here from sim/observation.py.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ..sim.motion import ACTION_BOUND
from ..sim.observation import LAYOUT_FIELDS, TEAMMATE_DIM, TEAMMATES_START, pursuer_observations
from ..sim.world import MAX_PURSUERS, MIN_PURSUERS, WorldConfig
from .model_card import CARD_KEY, FIELD_DEFINITIONS, OBSERVATION_RULES, ModelCard
from .onnx_policy import OBS_INPUTS, OUTPUTS, STATE_NAMES, OnnxPolicy
from .policy import MambaPolicy, TeamPolicy, load_policy

OPSET = 17
TEAMMATE_SLOTS = MAX_PURSUERS - 1
# The worked example of the card: 3 pursuers and the evader (x, y, heading, vx, vy), row of pursuer 1.
EXAMPLE_SCENE = ((-1.0, 0.5, 0.5, 0.1, 0.05), (0.8, -1.2, 2.0, -0.08, 0.15), (1.5, 1.0, -2.5, -0.12, -0.06),
                 (0.2, 0.3, 1.0, 0.15, 0.2))
EXAMPLE_PURSUER = 1


def observation_card(layout: str, example: dict | None = None) -> dict:
    """The card's specification of an observation layout (sim/observation.py) in words."""
    own, evader, mate = LAYOUT_FIELDS[layout]
    card = {"layout": layout, "self": list(own), "evader": list(evader), "teammate": list(mate),
            "units": "SI (m, m/s), pool frame of docs/conventions.md",
            "rules": dict(OBSERVATION_RULES), "fields": dict(FIELD_DEFINITIONS[layout])}
    if example is not None:
        card["example"] = example
    return card


def worked_example(layout: str) -> dict:
    """EXAMPLE_SCENE's observation of pursuer EXAMPLE_PURSUER in `layout`: the flat row and the tensors."""
    scene = np.array(EXAMPLE_SCENE, dtype=np.float64)
    n = len(scene) - 1
    row = pursuer_observations(scene[None, :, :2], scene[None, :, 3:], scene[None, :, 2], n, layout)[0, EXAMPLE_PURSUER]
    mates = np.zeros((TEAMMATE_SLOTS, TEAMMATE_DIM))
    mates[: n - 1] = row[TEAMMATES_START:].reshape(n - 1, TEAMMATE_DIM)
    names = [f"pursuer {i}" for i in range(n)] + ["evader"]
    return {"robots": [dict(robot=name, x=r[0], y=r[1], heading=r[2], vx=r[3], vy=r[4])
                       for name, r in zip(names, scene.tolist())],
            "team_size": n, "pursuer": EXAMPLE_PURSUER, "row": row.tolist(),
            "self_obs": row[:6].tolist(), "evader_obs": row[6:TEAMMATES_START].tolist(),
            "teammates": mates.tolist(), "teammate_mask": [k < n - 1 for k in range(TEAMMATE_SLOTS)]}


def _batch_first_reshape(g, x, shape: list):
    """One Reshape of x to `shape` (the traced sizes) with axis 0, the batch, left dynamic (-1)."""
    from torch.onnx import symbolic_helper

    target = torch.tensor([-1, *shape[1:]], dtype=torch.int64)
    return symbolic_helper._reshape_helper(g, x, g.op("Constant", value_t=target))


def _unflatten(g, x, dim, sizes):
    """aten::unflatten of an axis after the batch as one Reshape (the default reads the shape at run time)."""
    from torch.onnx import symbolic_helper, symbolic_opset13

    shape = symbolic_helper._get_tensor_sizes(x)
    middle = symbolic_helper._maybe_get_const(sizes, "is")
    if shape is None or None in shape or not isinstance(middle, list):  # sizes unknown at export
        return symbolic_opset13.unflatten(g, x, dim, sizes)
    d = symbolic_helper._get_const(dim, "i", "dim") % len(shape)
    if d == 0:
        return symbolic_opset13.unflatten(g, x, dim, sizes)
    if -1 in middle:
        middle[middle.index(-1)] = shape[d] // -math.prod(middle)
    return _batch_first_reshape(g, x, shape[:d] + middle + shape[d + 1:])


def _flatten(g, x, start, end):
    """aten::flatten as one Reshape (the default reads the shape at run time)."""
    from torch.onnx import symbolic_helper, symbolic_opset9

    shape = symbolic_helper._get_tensor_sizes(x)
    if shape is None or None in shape:
        return symbolic_opset9.flatten(g, x, start, end)
    first = symbolic_helper._get_const(start, "i", "start") % len(shape)
    last = symbolic_helper._get_const(end, "i", "end") % len(shape)
    return _batch_first_reshape(g, x, shape[:first] + [math.prod(shape[first:last + 1])] + shape[last + 1:])


@contextlib.contextmanager
def _batch_first_reshapes(opset: int):
    """While tracing a module whose every tensor has the batch on axis 0 (its only dynamic axis): each
    unflatten and flatten one Reshape to a constant shape, not the shape read, cut and joined at run time."""
    ops = {"aten::unflatten": _unflatten, "aten::flatten": _flatten}
    for name, symbolic in ops.items():
        torch.onnx.register_custom_op_symbolic(name, symbolic, opset)
    try:
        yield
    finally:
        for name in ops:
            torch.onnx.unregister_custom_op_symbolic(name, opset)


def trace_graph(module: nn.Module, example: tuple, out: Path, inputs: list[str], outputs: list[str],
                opset: int = OPSET) -> None:
    """Trace module(*example) into an ONNX graph at `out`, the batch axis (0) of every input and output dynamic."""
    with torch.no_grad(), warnings.catch_warnings(), _batch_first_reshapes(opset):
        # The tracer notes the shapes it keeps fixed (the 5 teammate slots) and the legacy exporter; both intended.
        warnings.simplefilter("ignore", category=torch.jit.TracerWarning)
        warnings.simplefilter("ignore", category=DeprecationWarning)
        warnings.filterwarnings("ignore", message="Constant folding - Only steps=1")
        torch.onnx.export(module, example, str(out), input_names=inputs, output_names=outputs,
                          dynamic_axes={name: {0: "batch"} for name in inputs + outputs}, opset_version=opset,
                          dynamo=False)


class PolicyStep(nn.Module):
    """`MambaPolicy.step` on the graph's inputs and one flat state row per pursuer (module docstring).

    The step runs once here, which forms the weight-only products it reads (`MambaPolicy._folded`) and keeps
    them: the trace then holds them as constants and records only the per-step arithmetic.
    """

    def __init__(self, net: MambaPolicy, slots: int = TEAMMATE_SLOTS):
        super().__init__()
        self.net, self.slots = net.eval(), slots
        start = net.init_state(1)
        # the state row: the parts of MambaPolicy.init_state in order, `valid` as 0/1
        self.parts = [] if net.temporal is None else [(name, tuple(t.shape[1:])) for name, t in zip(
            ("conv", "ssm", "window", "valid"), start)]
        self.width = sum(math.prod(shape) for _, shape in self.parts)
        with torch.no_grad():
            net.step(torch.zeros(1, TEAMMATES_START + TEAMMATE_DIM * slots, dtype=next(net.parameters()).dtype), *start,
                     torch.ones(1, slots, dtype=torch.bool))

    def forward(self, self_obs, evader_obs, teammates, teammate_mask, state):
        obs = torch.cat([self_obs, evader_obs, teammates.flatten(1)], -1)
        if not self.parts:  # no temporal branch: the step reads no state
            mu, sigma, *_ = self.net.step(obs, state, state, state, state, teammate_mask)
            return mu, sigma, state
        split = torch.split(state, [math.prod(shape) for _, shape in self.parts], -1)
        conv, ssm, window, valid = (part.reshape(-1, *shape) for part, (_, shape) in zip(split, self.parts))
        mu, sigma, *new = self.net.step(obs, conv, ssm, window, valid > 0, teammate_mask)
        new[-1] = new[-1].to(state.dtype)
        return mu, sigma, torch.cat([t.flatten(1) for t in new], -1)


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
        role="pursuer", variant=policy_variant(net), team_sizes=sizes,
        observation=observation_card(c.observation, worked_example(c.observation)),
        dt=world.dt, alpha=c.alpha, eta=c.eta, history_length=c.window,
        motion_profile=world.pursuer_profile.to_dict(), world=world.to_dict(),
        training={"trained_team_size": team.n_pursuers, "shared": team.shared,
                  "policy_config": dataclasses.asdict(c), **training},
        evaluation=evaluation)


def interface_card(step: PolicyStep) -> dict:
    """The card's description of the graph's inputs, outputs and state row."""
    c, t = step.net.config, step.net.temporal
    layouts = {} if t is None else {
        "conv": f"the temporal Mamba2's last {t.d_conv} conv inputs (xBC), (conv_dim {t.conv_dim}, d_conv "
                f"{t.d_conv}), oldest first",
        "ssm": f"the temporal Mamba2's SSM state, (nheads {t.nheads}, headdim {t.headdim}, d_state {t.d_state})",
        "window": f"the attention's last {c.window} keys and values, oldest first, each [key ({c.hidden}) | "
                  f"value ({c.hidden})]",
        "valid": f"{c.window} flags, 1 where the window slot holds a step of this episode, else 0"}
    parts, offset = [], 0
    for name, shape in step.parts:
        parts.append({"name": name, "offset": offset, "size": math.prod(shape), "layout": layouts[name]})
        offset += math.prod(shape)
    return {"inputs": {"self_obs": "(M, 6) float32", "evader_obs": "(M, 9) float32",
                       "teammates": f"(M, {step.slots}, 4) float32", "teammate_mask": f"(M, {step.slots}) bool",
                       "state": f"(M, {offset}) float32"},
            "outputs": {"mu": "(M, 2) float32, the deterministic action (clip to [-alpha, alpha])",
                        "sigma": "(M, 2) float32", "next_state": f"(M, {offset}) float32, the next step's state"},
            "state": {"width": offset, "parts": parts, "episode_start": "all zeros"}}


def export_network(net: MambaPolicy, card: ModelCard, out: str | Path, opset: int = OPSET) -> Path:
    """Write net's step graph with the card to `out`; checks it with onnx.checker.

    The card gains the graph's interface and the worked example's first-step action, run here.
    """
    import onnxruntime as ort

    if card.alpha != ACTION_BOUND:
        raise ValueError(f"policy α = {card.alpha} differs from the world's action bound {ACTION_BOUND}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    step = PolicyStep(copy.deepcopy(net).float())
    m, k = 2, step.slots
    example = (torch.zeros(m, 6), torch.zeros(m, 9), torch.zeros(m, k, TEAMMATE_DIM), torch.ones(m, k, dtype=torch.bool),
               torch.zeros(m, step.width))
    trace_graph(step, example, out, list(OBS_INPUTS + STATE_NAMES), list(OUTPUTS), opset)
    observation = dict(card.observation)
    if "example" in observation:
        ex = dict(observation["example"])
        session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
        feed = {"self_obs": np.array([ex["self_obs"]], np.float32),
                "evader_obs": np.array([ex["evader_obs"]], np.float32),
                "teammates": np.array([ex["teammates"]], np.float32), "teammate_mask": np.array([ex["teammate_mask"]]),
                "state": np.zeros((1, step.width), np.float32)}
        ex["mu_first_step"] = session.run(["mu"], feed)[0][0].tolist()
        observation["example"] = ex
    write_card(out, dataclasses.replace(card, observation=observation, interface=interface_card(step)))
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
    export_network(team.nets[pursuer_index], build_card(team, world, training=meta, evaluation={}), out)
    card = OnnxPolicy(out).card  # with the interface and the worked example's action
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


def export_evader(path: str | Path, out: str | Path, eval_episodes: int = 200, seed: int = 0) -> ModelCard:
    """The actor of an evader file as an ONNX graph (evader_obs (M, 18) → action (M, 2)) with its card;
    the card's evaluation (capture rates of the heuristics against it) is measured on the graph."""
    from ..sim.evaders import LearnedEvader
    from ..sim.observation import EVADER_LAYOUT, EVADER_OBS_DIM, EVADER_OBS_FIELDS
    from .ddpg_evader import EvaderTrainConfig, capture_rates, load_evader

    actor, metadata = load_evader(path)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    trace_graph(actor.float(), (torch.zeros(2, EVADER_OBS_DIM),), out, ["evader_obs"], ["action"])
    world = WorldConfig()
    card = ModelCard(role="evader", variant="ddpg_mlp",
                     observation={"layout": EVADER_LAYOUT, "fields": list(EVADER_OBS_FIELDS),
                                  "units": "SI (m, m/s); evader body frame (sim/observation.py)"},
                     team_sizes=list(range(MIN_PURSUERS, MAX_PURSUERS + 1)), dt=world.dt, alpha=actor.alpha,
                     eta=0.0, history_length=1, motion_profile=world.evader_profile.to_dict(), world=world.to_dict(),
                     training=metadata)
    write_card(out, card, doc="sharkswarm learned (DDPG) evader policy: one control step")
    if eval_episodes:
        rates = capture_rates(LearnedEvader(out), EvaderTrainConfig(eval_episodes=eval_episodes), seed,
                              ["intercept", "pure_pursuit"])
        card = dataclasses.replace(card, evaluation={"episodes": eval_episodes, "seed": seed, "capture_rate": rates})
        write_card(out, card, doc="sharkswarm learned (DDPG) evader policy: one control step")
    return card
