"""The model card an exported policy carries in its ONNX metadata_props (torch-free).

One JSON document under the key `sharkswarm.model_card`. It tells the pool computer
what the graph expects and how it was made, so the runtime can refuse a model that
does not fit its configuration and say what differs:

    card_version         format version of this document (CARD_VERSION)
    role                 "pursuer" or "evader"
    variant              policy variant (full, no_history, no_relation, mlp, …)
    observation          the observation, specified completely: layout name, field names in order
                         (self, evader, per-teammate), and in words the frame, heading reference,
                         units, sign conventions, each field's definition, the teammate order and
                         the "real teammates first" rule, which fields go to which input tensor,
                         the episode start, and a worked example row (OBSERVATION_RULES,
                         FIELD_DEFINITIONS; models/export.py `observation_card`)
    team_sizes           pursuer team sizes the graph supports
    dt                   control period (s) it was trained with
    alpha, eta           action amplitude α and σ floor η
    history_length       L, the temporal window the fusion attends to
    action_to_command    the affine map a → (ω, b) and the motion profile it uses
    world                the simulated pool it was trained in (WorldConfig)
    training             training config and code version
    evaluation           evaluation results measured at export
    interface            the graph's inputs, outputs and recurrent state layout (optional: cards
                         written before it have none)
"""

from __future__ import annotations

import json
from dataclasses import MISSING, asdict, dataclass, field, fields

from ..graphs import CARD_KEY  # noqa: F401 - the card's metadata key, where models/export.py writes it
CARD_VERSION = 1
# The observation in words, for someone building it without this code base (firmware, another
# language). Keys of OBSERVATION_RULES and FIELD_DEFINITIONS go into the card as they are.
OBSERVATION_RULES = {
    "frame": "pool frame (docs/conventions.md): origin at the pool centre, x to the right and y up as seen "
             "from the overhead camera, z out of the water towards the camera (right-handed); walls at "
             "|x| = |y| = half_size (see world.half_size)",
    "heading": "theta in radians, counter-clockwise from +x; only cos and sin of headings enter, so any "
               "branch (e.g. (-pi, pi]) gives the same observation",
    "units": "SI without scaling: metres, metres per second, radians; velocities are over ground (the "
             "tracker's velocity estimate, not heading times speed)",
    "signs": "every relative quantity is other minus self: evader offset = evader position - own position, "
             "teammate offset = teammate position - own position, teammate velocity difference = teammate "
             "velocity - own velocity",
    "robots": "a world of N pursuers (indices 0 .. N-1) and one evader (index N); each pursuer has its own "
              "row, computed from its own pose and everyone else's at the same camera stamp",
    "teammates": "the N-1 other pursuers, in ascending pursuer index, the pursuer itself skipped (pursuer 1 "
                 "of 3 has teammates 0 then 2). Real teammates first: in the teammates input, slots "
                 "0 .. N-2 hold them and teammate_mask is true exactly there; slots N-1 .. 4 are padding "
                 "(mask false, values ignored, zeros by convention). A mask with a gap (true after false) "
                 "or another teammate order gives different actions: the relational scan reads the tokens "
                 "in slot order",
    "flat_row": "OnnxPolicy.step takes one flat row per pursuer: self fields, evader fields, then the "
                "teammate fields of teammates 0 .. N-2 (15 + 4 (N-1) numbers)",
    "tensors": "self_obs (M, 6) = the self fields in order; evader_obs (M, 9) = the evader fields in order; "
               "teammates (M, 5, 4): slot k = the teammate fields of teammate k; teammate_mask (M, 5) bool; "
               "float32; M = pursuers stepped in one call, rows independent",
    "episode_start": "at an episode's first control step every row of the recurrent state is zero "
                     "(interface.state); each later step feeds back that row's next_state",
}
_BODY = ("body frame of the pursuer: forward along its heading (cos theta, sin theta), left 90 degrees "
         "anticlockwise of it (-sin theta, cos theta); a pool-frame vector (ux, uy) becomes "
         "(ux cos theta + uy sin theta, -ux sin theta + uy cos theta)")
FIELD_DEFINITIONS = {
    "world-v1": {
        "x": "own position x (m), pool frame", "y": "own position y (m), pool frame",
        "cos_heading": "cos theta, theta = own heading", "sin_heading": "sin theta",
        "vx": "own velocity x (m/s), pool frame", "vy": "own velocity y (m/s), pool frame",
        "evader_dx": "evader x - own x (m)", "evader_dy": "evader y - own y (m)",
        "evader_distance": "sqrt(evader_dx^2 + evader_dy^2) (m)",
        "evader_vx": "evader velocity x (m/s), pool frame", "evader_vy": "evader velocity y (m/s), pool frame",
        "evader_x": "evader position x (m), pool frame", "evader_y": "evader position y (m), pool frame",
        "evader_cos_heading": "cos theta_e, theta_e = evader heading", "evader_sin_heading": "sin theta_e",
        "teammate_dx": "teammate x - own x (m)", "teammate_dy": "teammate y - own y (m)",
        "teammate_dvx": "teammate velocity x - own velocity x (m/s)",
        "teammate_dvy": "teammate velocity y - own velocity y (m/s)",
    },
    "ego-v2": {
        "body_frame": _BODY,
        "x": "own position x (m), pool frame", "y": "own position y (m), pool frame",
        "cos_heading": "cos theta, theta = own heading", "sin_heading": "sin theta",
        "v_forward": "own velocity (pool frame) in the body frame: forward part (m/s)",
        "v_left": "own velocity in the body frame: left part (m/s)",
        "evader_forward": "(evader position - own position) in the body frame: forward part (m)",
        "evader_left": "(evader position - own position) in the body frame: left part (m)",
        "evader_distance": "|evader position - own position| (m)",
        "evader_v_forward": "evader velocity (absolute, pool frame) in the body frame: forward part (m/s)",
        "evader_v_left": "evader velocity in the body frame: left part (m/s)",
        "evader_x": "evader position x (m), pool frame", "evader_y": "evader position y (m), pool frame",
        "evader_cos_relative_heading": "cos(theta_e - theta), theta_e = evader heading",
        "evader_sin_relative_heading": "sin(theta_e - theta)",
        "teammate_forward": "(teammate position - own position) in the body frame: forward part (m)",
        "teammate_left": "(teammate position - own position) in the body frame: left part (m)",
        "teammate_dv_forward": "(teammate velocity - own velocity) in the body frame: forward part (m/s)",
        "teammate_dv_left": "(teammate velocity - own velocity) in the body frame: left part (m/s)",
    },
}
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
    interface: dict = field(default_factory=dict)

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
