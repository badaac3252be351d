"""Run an exported policy step graph with onnxruntime (torch-free: the pool computer's side).

`OnnxPolicy` loads the graph and its model card, builds the episode-start state and steps
it after validating every input; `OnnxPursuer` holds the state per pursuer and serves the
pursuer interface of sim/pursuers.py (`reset`, `act`), so `shark-policy eval` and the
runtime's agents run exactly the graph that goes to the pool.

Graph interface (models/export.py writes it; batch axis M is dynamic; K = 5 teammate slots,
the N − 1 real teammates first, the rest masked out; S from the card's interface):

    inputs   self_obs (M, 6), evader_obs (M, 9), teammates (M, K, 4), teammate_mask (M, K) bool,
             state (M, S), zeros at an episode's start
    outputs  mu (M, 2), sigma (M, 2), next_state (M, S)

A graph is refused unless its card names an observation layout this code builds with the
same fields in the same order (sim/observation.py LAYOUT_FIELDS): a reordered layout of the
same width would otherwise run, silently wrong.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..sim.observation import (EVADER_SLICE, LAYOUT_FIELDS, SELF_SLICE, TEAMMATE_DIM, TEAMMATES_START, WORLD_V1,
                               check_layout)
from ..graphs import CARD_KEY, open_graph
from .model_card import ModelCard

OBS_INPUTS = ("self_obs", "evader_obs", "teammates", "teammate_mask")
STATE_NAMES = ("state",)
OUTPUTS = ("mu", "sigma", "next_state")


@dataclass
class PolicyState:
    """Recurrent state of M pursuers for one model (arrays with the batch axis first)."""

    model_id: str
    arrays: dict[str, np.ndarray]

    @property
    def batch_size(self) -> int:
        return next(iter(self.arrays.values())).shape[0]

    def take(self, index) -> "PolicyState":
        return PolicyState(self.model_id, {k: v[index] for k, v in self.arrays.items()})


def check_observation_card(observation: dict, layout: str) -> None:
    """ValueError unless the card's field lists are exactly `layout`'s in this code (order included)."""
    for part, code in zip(("self", "evader", "teammate"), LAYOUT_FIELDS[layout]):
        card = observation.get(part)
        if card != list(code):
            raise ValueError(f"the model card's {part} fields {card} are not those of observation layout "
                             f"{layout!r} in this code {list(code)}; the graph would read the observation wrongly")


class OnnxPolicy:
    """An exported step graph and its model card."""

    def __init__(self, path: str | Path, threads: int = 1):
        graph = open_graph(path, "policy graph", threads)
        self.path, self.session = graph.path, graph.session
        self.model_id = hashlib.sha256(graph.blob).hexdigest()[:16]
        if graph.card is None:
            raise ValueError(f"{str(path)!r} has no sharkswarm model card (metadata key {CARD_KEY!r})")
        self.card = ModelCard.from_json(graph.card)
        try:  # cards written before layouts were versioned describe world-v1
            self.layout = check_layout(self.card.observation.get("layout", WORLD_V1))
            check_observation_card(self.card.observation, self.layout)
        except ValueError as err:
            raise ValueError(f"{str(path)!r}: {err}") from None
        inputs = {i.name: i for i in self.session.get_inputs()}
        expected = set(OBS_INPUTS + STATE_NAMES)
        if set(inputs) != expected or {o.name for o in self.session.get_outputs()} != set(OUTPUTS):
            raise ValueError(f"{str(path)!r} does not have the step-graph interface of this code "
                             f"(inputs {sorted(inputs)}); "
                             "re-export it with `shark-policy export`")
        # State shapes after the batch axis, read off the graph itself.
        self.state_shapes = {name: tuple(inputs[name].shape[1:]) for name in STATE_NAMES}
        self.teammate_slots = int(inputs["teammates"].shape[1])
        self.state_dtypes = {name: np.bool_ if "bool" in inputs[name].type else np.float32 for name in STATE_NAMES}
        self._shapes: dict[tuple[int, int], tuple] = {}  # (rows, observation width) → teammate mask, zeros

    def initial_state(self, batch_size: int) -> PolicyState:
        """The episode-start state: zeros, and no valid history."""
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        return PolicyState(self.model_id, {name: np.zeros((batch_size, *self.state_shapes[name]),
                                                          dtype=self.state_dtypes[name])
                                           for name in STATE_NAMES})

    def step(self, obs: np.ndarray, state: PolicyState) -> tuple[np.ndarray, np.ndarray, PolicyState]:
        """μ, σ (M, 2) and the next state for flat observations obs (M, D) of one team size."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2:
            raise ValueError(f"observations must be (M, D), got shape {obs.shape}")
        m, width = obs.shape
        shape = self._shapes.get((m, width))
        if shape is None:
            shape = self._shape(m, width)
        mask, zeros = shape
        # 0 · x is NaN exactly where x is NaN or infinite; this product costs a fraction of np.isfinite here
        if not math.isfinite(obs.reshape(-1).dot(zeros)):
            bad = sorted(set(np.nonzero(~np.isfinite(obs))[0].tolist()))
            raise ValueError(f"observations of rows {bad} contain NaN or infinite values")
        self._check_state(state, m)
        mates = np.zeros((m, self.teammate_slots, TEAMMATE_DIM), dtype=np.float32)
        mates.reshape(m, -1)[:, : width - TEAMMATES_START] = obs[:, TEAMMATES_START:]
        # onnxruntime makes the column slices contiguous itself, cheaper than numpy copies here
        mu, sigma, next_state = self.session.run(OUTPUTS, {"self_obs": obs[:, SELF_SLICE],
                                                           "evader_obs": obs[:, EVADER_SLICE], "teammates": mates,
                                                           "teammate_mask": mask, "state": state.arrays["state"]})
        return mu, sigma, PolicyState(self.model_id, {"state": next_state})

    def _shape(self, m: int, width: int) -> tuple[np.ndarray, np.ndarray]:
        """The teammate mask of M rows of `width` and M · width zeros (kept, read-only); ValueError for a
        width no team size has."""
        n_mates, rest = divmod(width - TEAMMATES_START, TEAMMATE_DIM)
        if n_mates < 0 or rest:
            raise ValueError(f"observation width {width} is not 15 + 4 (N − 1) for any team size N")
        if n_mates + 1 not in self.card.team_sizes:
            raise ValueError(f"team size {n_mates + 1} not supported by this model ({self.card.team_sizes})")
        mask = np.zeros((m, self.teammate_slots), dtype=np.bool_)
        mask[:, :n_mates] = True
        zeros = np.zeros(m * width, dtype=np.float32)
        mask.flags.writeable = zeros.flags.writeable = False
        self._shapes[(m, width)] = mask, zeros
        return mask, zeros

    def _check_state(self, state: PolicyState, batch: int) -> None:
        if not isinstance(state, PolicyState):
            raise TypeError(f"state must be a PolicyState from initial_state(), got {type(state).__name__}")
        if state.model_id != self.model_id:
            raise ValueError(f"state belongs to another model ({state.model_id}), not {self.model_id}")
        for name in STATE_NAMES:
            arr = state.arrays.get(name)
            want = (batch, *self.state_shapes[name])
            if arr is None or arr.shape != want:
                raise ValueError(f"state {name} must have shape {want}, got "
                                 f"{None if arr is None else arr.shape}")


class OnnxPursuer:
    """Deterministic pursuers (actions μ) from an exported graph, one recurrent state each."""

    def __init__(self, policy: OnnxPolicy | str | Path, name: str | None = None):
        self.policy = policy if isinstance(policy, OnnxPolicy) else OnnxPolicy(policy)
        self.name = name or self.policy.path.stem
        self.observation = self.policy.layout  # the layout the world must build for it
        self.state: PolicyState | None = None

    def reset(self, batch_size: int) -> None:
        self.state = None  # sized at the first act(), when the team size is known

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions (B, N, 2) for observations (B, N, D), stepping every pursuer's state."""
        obs = np.asarray(obs)
        b, n, d = obs.shape
        if self.state is None:
            self.state = self.policy.initial_state(b * n)
        elif self.state.batch_size != b * n:
            raise ValueError(f"{b}×{n} pursuers after an episode started with {self.state.batch_size}; call reset()")
        mu, _, self.state = self.policy.step(obs.reshape(b * n, d), self.state)
        return mu.reshape(b, n, 2).astype(np.float64)
