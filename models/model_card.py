"""The model card an exported policy carries in its ONNX metadata_props (torch-free).

One JSON document under the key `sharkswarm.model_card`. It tells the pool computer
what the graph expects and how it was made, so the runtime can refuse a model that
does not fit its configuration and say what differs:

    card_version         format version of this document (CARD_VERSION)
    role                 "pursuer" or "evader"
    variant              policy variant (full, no_history, no_relation, mlp, …)
    observation          field names in order: self, evader, per-teammate (sim/observation.py)
    team_sizes           pursuer team sizes the graph supports
    dt                   control period (s) it was trained with
    alpha, eta           action amplitude α and σ floor η
    history_length       L, the temporal window the fusion attends to
    action_to_command    the affine map a → (ω, b) and the motion profile it uses
    world                the simulated pool it was trained in (WorldConfig)
    training             training config and code version
    evaluation           evaluation results measured at export
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, field, fields

CARD_KEY = "sharkswarm.model_card"
CARD_VERSION = 1
ACTION_MAP = {"omega_hz": "max_frequency * (a[0] + alpha) / (2 * alpha)",
              "offset_rad": "max_offset * a[1] / alpha"}


@dataclass
class ModelCard:
    role: str
    variant: str
    observation: dict
    team_sizes: list[int]
    dt: float
    alpha: float
    eta: float
    history_length: int
    motion_profile: dict
    world: dict
    training: dict = field(default_factory=dict)
    evaluation: dict = field(default_factory=dict)
    action_to_command: dict = field(default_factory=lambda: dict(ACTION_MAP))
    card_version: int = CARD_VERSION

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "ModelCard":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"model card is not valid JSON: {err}") from None
        if not isinstance(data, dict):
            raise ValueError("model card is not a JSON object")
        version = data.get("card_version")
        if version != CARD_VERSION:
            raise ValueError(f"model card version {version!r} is not supported (expected {CARD_VERSION})")
        names = {f.name for f in fields(cls)}
        required = {f.name for f in fields(cls) if f.default is MISSING and f.default_factory is MISSING}
        missing = sorted(required - set(data))
        if missing:
            raise ValueError(f"model card lacks {missing}")
        return cls(**{k: v for k, v in data.items() if k in names})

    def differences(self, *, dt: float | None = None, n_pursuers: int | None = None,
                    motion_profile: dict | None = None, observation: dict | None = None,
                    role: str | None = None, tolerance: float = 1e-9) -> list[str]:
        """What in a configuration does not fit this model, one sentence per difference."""
        out = []
        if role is not None and role != self.role:
            out.append(f"the model is a {self.role} policy, the configuration asks for a {role}")
        if dt is not None and abs(dt - self.dt) > tolerance:
            out.append(f"control period: model trained at dt = {self.dt} s, configuration has {dt} s")
        if n_pursuers is not None and n_pursuers not in self.team_sizes:
            out.append(f"team size {n_pursuers} not supported (model supports {self.team_sizes})")
        if observation is not None and observation != self.observation:
            out.append("observation layout differs from the model's")
        if motion_profile is not None:
            for key, trained in self.motion_profile.items():
                if key in motion_profile and abs(float(motion_profile[key]) - float(trained)) > 1e-6:
                    out.append(f"motion profile {key}: model trained with {trained}, "
                               f"configuration has {motion_profile[key]}")
        return out
