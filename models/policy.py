"""The Mamba policy of M²GRPO (paper, Method: Mamba Policy) and the team of pursuers that runs it.

One pursuer's network, observation o_t = [s_t, g_t, p_t] (sim/observation.py):

    temporal    F_tem = Mamba2(Linear(x_t)) over the pursuer's history, causal from the episode
                start (Eq. 1); x_t = [s_t, g_t, mean_j p_t^j] so the width does not depend on N.
    relational  N + 1 tokens (self, evader, one per other pursuer), each mapped by its type's
                Linear + LayerNorm, through BiMamba2 (Eq. 2): a forward Mamba2 over the tokens
                plus a second Mamba2 over the reversed tokens, flipped back; the two outputs are
                summed per token and averaged over tokens into F_rel. Any N in 2–6 works.
    fusion      H = F_rel + MHA(F_rel, W, W; M) (Eq. 3), W = F_tem of the last L steps, M masks the
                window slots before the episode start; the residual keeps F_rel's information.
    head        μ = tanh(W_μ H') α, σ = softplus(W_σ H') + η (Eq. 4), H' = SiLU(Linear(H)),
                α = 2, η = 1e-3.

Ablations (paper, Table: ablation), one switch each: `use_history=False` drops the temporal
branch (H = F_rel); `use_relation=False` drops the relational branch (the current F_tem is
the query; `temporal_teammates=False` also zeroes x_t's mean teammate features); `backbone="mlp"`
replaces both by an MLP on x_t.

How it is computed (the same function, fewer and larger operations; tests/models/test_policy.py
checks it against the layer-by-layer reference outputs): a Linear straight into a Mamba2's in_proj is
one product; a LayerNorm only divides its centred input by a per-token scalar s, so in_proj(LN(W x +
b)) = (W_in γ C W) x / s + (W_in γ C b) / s + W_in β (C centres, γ, β the norm's affine) is a product
of the 4–9 raw features rather than of the hidden-wide token, and with the depthwise convolutions
over the tokens (linear too) every token's in_proj and conv for both directions is one product; the
reversed scan is the anti-causal scan of the same tokens (models/mamba2.py `bidirectional`); out_proj
is linear, so the token average is taken before it; a step's attention keys and values are projected
once, when it enters the window. These weight-only products are kept between calls while no weight
changes (`_folded`), and `forward` can skip the steps after an episode's end (`active`).

Two paths compute the same numbers: `forward` over whole trajectories (training, one
batched call) and `step` with an explicit state for deployment (exported to ONNX):

    conv_state (M, conv_dim, d_conv), ssm_state (M, nheads, headdim, d_state)  temporal Mamba2
    window (M, L, 2·hidden)   the attention keys | values of the last L temporal features, oldest first
    valid  (M, L) bool        which window slots hold a step of this episode

with M the number of pursuers being stepped; `init_state(M)` gives the episode-start state.

Team (`TeamPolicy`): by default one network shared by all pursuers (parameter sharing, any
team size 2–6); `shared=False` gives one network per pursuer (the paper's π_θi) for a fixed N.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .. import fields
from ..fields import PositiveInt
from ..sim.observation import (DEFAULT_LAYOUT, EVADER_DIM, EVADER_SLICE, SELF_DIM, SELF_SLICE, TEAMMATE_DIM,
                               TEAMMATES_START, Layout)
from .mamba2 import Mamba2, bidirectional, bidirectional_weights

SUMMARY_DIM = SELF_DIM + EVADER_DIM + TEAMMATE_DIM
CHECKPOINT_FORMAT = "sharkswarm-m2grpo-policy"


@dataclass(frozen=True)
class PolicyConfig:
    hidden: PositiveInt = 64  # paper: hidden dimension 64
    window: PositiveInt = 16  # L: temporal features the fusion attends to
    d_state: int = 16
    expand: int = 1
    headdim: int = 16
    attention_heads: PositiveInt = 4
    use_history: bool = True
    use_relation: bool = True
    backbone: Literal["mamba", "mlp"] = "mamba"
    # the temporal branch's x_t holds the mean teammate features (False: zeroed, so that without the
    # relational branch the policy sees no teammate at all — the strict reading of Table I's "no relation")
    temporal_teammates: bool = True
    alpha: float = 2.0  # action amplitude α
    eta: float = 1e-3  # σ floor η
    observation: Layout = DEFAULT_LAYOUT  # the observation layout it reads (sim/observation.py)

    def __post_init__(self) -> None:
        fields.check(self, "policy config")
        if self.backbone == "mamba" and not (self.use_history or self.use_relation):
            raise ValueError("a mamba policy needs use_history or use_relation (or use backbone='mlp')")
        if self.hidden % self.attention_heads:
            raise ValueError(f"policy: hidden ({self.hidden}) must be a multiple of attention_heads "
                             f"({self.attention_heads})")


def teammate_weights(obs: Tensor, teammate_mask: Tensor | None) -> Tensor:
    """Per-teammate weights (..., N − 1, 1): the mask as floats, all ones without one."""
    k = (obs.shape[-1] - TEAMMATES_START) // TEAMMATE_DIM
    if teammate_mask is None:
        return obs.new_ones(*obs.shape[:-1], k, 1)
    return teammate_mask.to(obs.dtype)[..., None]


def summary_features(obs: Tensor, teammate_mask: Tensor | None = None) -> Tensor:
    """x = [s, g, mean over (unmasked) teammates of p^j], (..., D) → (..., 19)."""
    mates = obs[..., TEAMMATES_START:].unflatten(-1, (-1, TEAMMATE_DIM))
    w = teammate_weights(obs, teammate_mask)
    return torch.cat([obs[..., :TEAMMATES_START], (mates * w).sum(-2) / w.sum(-2)], dim=-1)


class Attention(nn.Module):
    """Multi-head attention of one query over a window of keys/values with a validity mask (ONNX-friendly)."""

    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q, self.k, self.v, self.out = (nn.Linear(dim, dim) for _ in range(4))

    def keys_values(self, features: Tensor) -> Tensor:
        """[k | v] of features (…, h) → (…, 2h): what a window slot holds."""
        return F.linear(features, torch.cat([self.k.weight, self.v.weight]), torch.cat([self.k.bias, self.v.bias]))

    def forward(self, query: Tensor, window: Tensor, valid: Tensor) -> Tensor:
        """query (M, h), window of keys | values (M, L, 2h), valid (M, L) with at least one True per row → (M, h)."""
        d = query.shape[-1] // self.heads
        q = self.q(query).unflatten(-1, (self.heads, d))  # unflatten keeps the batch axis dynamic in ONNX
        k, v = (t.unflatten(-1, (self.heads, d)) for t in window.chunk(2, dim=-1))
        # broadcast products, not einsum: its batched matmul of many tiny matrices is slow on CPU
        scores = (q[:, None] * k).sum(-1) / d**0.5  # (M, L, heads)
        weights = scores.masked_fill(~valid[:, :, None], -torch.inf).softmax(1)
        return self.out((weights[..., None] * v).sum(1).flatten(-2))

    def over_episode(self, queries: Tensor, features: Tensor, window: int) -> Tensor:
        """Every step's attention over its window at once: queries, features (M, T, h) → (M, T, h).

        Step t attends to the features of steps max(0, t − window + 1) … t, as `forward` does on
        the step path's window; here as one masked T × T product per sequence and head.
        """
        d = features.shape[-1] // self.heads
        q = self.q(queries).unflatten(-1, (self.heads, d)).transpose(1, 2)  # (M, heads, T, d)
        k, v = (t.unflatten(-1, (self.heads, d)).transpose(1, 2) for t in self.keys_values(features).chunk(2, -1))
        t = torch.arange(features.shape[1], device=features.device)
        lag = t[:, None] - t[None, :]  # query step − key step
        scores = (q @ k.transpose(-1, -2)) / d**0.5
        weights = scores.masked_fill(~((lag >= 0) & (lag < window)), -torch.inf).softmax(-1)
        return self.out((weights @ v).transpose(1, 2).flatten(-2))


def fold_projection(linear: nn.Linear, projection: Tensor, norm: nn.LayerNorm | None = None) -> tuple:
    """The weight-only part of projection @ norm(linear(x)) (bias-free projection (P, h); norm a LayerNorm or
    none), which `projected` applies to x as one product of the raw features.

    Without a norm it is (P W) x + P b. With one, LN(u) = γ (C u) / s + β with C u = u − mean(u) and
    s = sqrt(mean((C u)²) + eps) a scalar per row, so P LN(W x + b) = (P γ C W) x / s + (P γ C b) / s + P β.
    """
    if norm is None:
        return projection @ linear.weight, projection @ linear.bias
    w_c = linear.weight - linear.weight.mean(0)  # C W
    b_c = linear.bias - linear.bias.mean()  # C b
    g = projection * norm.weight
    return g @ w_c, g @ b_c, projection @ norm.bias, w_c, b_c, norm.eps


def projected(x: Tensor, folded: tuple) -> Tensor:
    """projection @ norm(linear(x)) from `fold_projection`'s weights."""
    if len(folded) == 2:
        return F.linear(x, *folded)
    weight, bias, offset, w_c, b_c, eps = folded
    inv_s = torch.rsqrt(F.linear(x, w_c, b_c).square().mean(-1, keepdim=True) + eps)
    return F.linear(x, weight, bias) * inv_s + offset


class MambaPolicy(nn.Module):
    """One pursuer's Gaussian policy π(a | o_t, h_t)."""

    def __init__(self, config: PolicyConfig = PolicyConfig()):
        super().__init__()
        self.config = c = config
        h = c.hidden
        mamba = dict(d_state=c.d_state, expand=c.expand, headdim=c.headdim)
        self.temporal = self.relational = None
        if c.backbone == "mlp":
            self.mlp = nn.Sequential(nn.Linear(SUMMARY_DIM, h), nn.SiLU(), nn.Linear(h, h), nn.SiLU())
        if c.backbone == "mamba" and c.use_history:
            self.temporal_in = nn.Linear(SUMMARY_DIM, h)
            self.temporal = Mamba2(h, chunk_size=16, **mamba)
        if c.backbone == "mamba" and c.use_relation:
            self.token_in = nn.ModuleDict(dict(self_=nn.Linear(SELF_DIM, h), evader=nn.Linear(EVADER_DIM, h),
                                               teammate=nn.Linear(TEAMMATE_DIM, h)))
            self.token_norm = nn.ModuleDict({k: nn.LayerNorm(h) for k in self.token_in})
            self.relational = Mamba2(h, chunk_size=8, **mamba)
            self.relational_reversed = Mamba2(h, chunk_size=8, **mamba)
        if self.temporal is not None:
            self.fusion = Attention(h, c.attention_heads)
        self.trunk = nn.Linear(h, h)
        self._folded_cache = {}  # n_tokens → (the weights' versions, `_folded`)
        self._weights = None
        self.mu = nn.Linear(h, 2)
        self.sigma = nn.Linear(h, 2)

    # ---- branches ---------------------------------------------------------------------
    def _relational(self, obs: Tensor, folded: dict, teammate_mask: Tensor | None = None) -> Tensor:
        """F_rel (..., hidden) from the current observations (..., D): BiMamba2 over N + 1 tokens.

        teammate_mask (..., N − 1) marks real teammates; they must come first (padding last), so
        neither scan carries a padded token into a real one and padding changes nothing. Every
        token's in_proj for both directions and both directions' convolutions over the tokens are one
        product of v = [x_t r_t | r_t | present_t] (`fold_projection`; r_t = 1 / s_t, x_t the token's
        raw features), both scans run as one pass (models/mamba2.py `bidirectional`), and the average
        over the real tokens is taken before out_proj.
        """
        lead, d = obs.shape[:-1], obs.shape[-1]
        obs = obs.reshape(-1, d)
        n_tokens = self._n_tokens(d)
        w = folded["bidirectional"]
        centred = F.linear(obs, *folded["centre"]).unflatten(-1, (n_tokens, -1))  # C (W x_t + b) per token
        mask = None if teammate_mask is None else teammate_mask.reshape(-1, teammate_mask.shape[-1])
        # (M', N + 1): self, evader, real teammates; no len(obs), which the ONNX tracer would fix as a constant
        present = torch.cat([torch.ones_like(obs[:, :2]), teammate_weights(obs, mask)[..., 0]], -1)
        scale = torch.rsqrt(centred.square().mean(-1) + folded["eps"]) * present  # r_t, 0 for a padded token
        v = torch.cat([obs * (scale @ folded["columns"]), scale, present], -1)
        zdt, conv = F.linear(v, folded["tokens"]).split([n_tokens * 2 * (w.d_inner + w.dt_bias.shape[-1]),
                                                         n_tokens * 2 * w.band.shape[-1]], -1)
        z, dt = zdt.unflatten(-1, (n_tokens, 2, -1)).split([w.d_inner, w.dt_bias.shape[-1]], -1)
        y = bidirectional(w, z, conv.unflatten(-1, (n_tokens, 2, -1)), dt, present)  # (M', N + 1, 2, d_inner)
        pooled = (y * present[..., None, None]).sum(1) / present.sum(1)[:, None, None]  # averages before out_proj
        return F.linear(pooled.flatten(1), folded["out_proj"]).unflatten(0, lead)

    def _query(self, obs: Tensor, current: Tensor | None, folded: dict,
               teammate_mask: Tensor | None = None) -> Tensor:
        """obs (…, D), current temporal feature (…, h) → the fusion's query (F_rel, or F_tem without
        the relational branch), or the MLP backbone's features."""
        if self.config.backbone == "mlp":
            return self.mlp(summary_features(obs, teammate_mask))
        return self._relational(obs, folded, teammate_mask) if self.relational is not None else current

    def _head(self, fused: Tensor) -> tuple[Tensor, Tensor]:
        """H → μ, σ (Eq. 4)."""
        c = self.config
        trunk = F.silu(self.trunk(fused))
        mu = torch.tanh(self.mu(trunk)) * c.alpha
        sigma = F.softplus(self.sigma(trunk)) + c.eta
        return mu, sigma

    # ---- the two paths --------------------------------------------------------------
    def forward(self, obs: Tensor, teammate_mask: Tensor | None = None,
                active: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Parallel pass over trajectories obs (M, T, D), each from its episode's first step → μ, σ (M, T, 2).

        teammate_mask (M, N − 1) or (M, T, N − 1) bool, real teammates first: lets trajectories of
        smaller teams, padded to a common width, share a batch (None: every slot is a teammate).
        active (M, T) bool: the steps whose outputs are wanted (a trajectory's steps before its episode
        ended); the per-step branches run on those alone and every other step reads μ = 0, σ = 1.
        """
        m, t, d = obs.shape
        if teammate_mask is not None:
            teammate_mask = teammate_mask.reshape(m, -1, teammate_mask.shape[-1]).expand(m, t, -1)
        current, folded = None, self._folded(self._n_tokens(d))
        if self.temporal is not None:
            y = self.temporal.mix(self._temporal_projection(obs, folded, teammate_mask), return_state=False)[0]
            current = self.temporal.out_proj(y)  # (M, T, h)
        if active is None:
            query = self._query(obs, current, folded, teammate_mask)
        else:  # the query of the active steps, zeros elsewhere
            rows = active.nonzero(as_tuple=True)
            query = obs.new_zeros(m, t, self.config.hidden).index_put(rows, self._query(
                obs[rows], None if current is None else current[rows], folded,
                None if teammate_mask is None else teammate_mask[rows]))
        fused = query if self.temporal is None else query + self.fusion.over_episode(query, current,
                                                                                     self.config.window)  # Eq. 3
        if active is None:
            return self._head(fused)
        mu, sigma = self._head(fused[rows])
        return obs.new_zeros(m, t, 2).index_put(rows, mu), obs.new_ones(m, t, 2).index_put(rows, sigma)

    def _temporal_projection(self, obs: Tensor, folded: dict, teammate_mask: Tensor | None) -> Tensor:
        """The temporal Mamba2's in_proj of temporal_in(x_t), one product of the summary features x_t (the
        mean teammate features zeroed unless temporal_teammates)."""
        x = summary_features(obs, teammate_mask)
        if not self.config.temporal_teammates:
            x = torch.cat([x[..., :TEAMMATES_START], torch.zeros_like(x[..., TEAMMATES_START:])], dim=-1)
        return projected(x, folded["temporal"])

    @staticmethod
    def _n_tokens(d: int) -> int:
        """N + 1 tokens of an observation of width d: an int under the ONNX tracer too (`_folded`'s key)."""
        return int(2 + (d - TEAMMATES_START) // TEAMMATE_DIM)

    def _folded(self, n_tokens: int) -> dict:
        """The weight-only products the branches read (module docstring; the relational ones for n_tokens).

        Under autograd they are formed on every call; otherwise they are kept until a weight changes
        (a parameter's storage or in-place version: an optimiser step, load_state_dict, .to()), so that a
        rollout's thousands of steps on one set of weights form them once.
        """
        key = None
        if not torch.is_grad_enabled():
            if self._weights is None:
                self._weights = list(self.parameters())  # the same Parameter objects for the module's life
            key = tuple((p.data_ptr(), p._version) for p in self._weights)
            kept = self._folded_cache.get(n_tokens)
            if kept is not None and kept[0] == key:
                return kept[1]
        folded = {}
        if self.temporal is not None:
            folded["temporal"] = fold_projection(self.temporal_in, self.temporal.in_proj.weight)
        if self.relational is not None:
            folded.update(self._fold_relational(n_tokens))
        if key is not None:
            self._folded_cache[n_tokens] = (key, folded)
        return folded

    def _fold_relational(self, n_tokens: int) -> dict:
        """The relational branch's weight-only products for N + 1 = n_tokens tokens (`_relational`)."""
        fwd, bwd = self.relational, self.relational_reversed
        w = bidirectional_weights(fwd, bwd, n_tokens)
        di, cd, nh = fwd.d_inner, fwd.conv_dim, fwd.nheads
        width, d = di + cd + nh, TEAMMATES_START + TEAMMATE_DIM * (n_tokens - 2)
        in_proj = torch.cat([fwd.in_proj.weight, bwd.in_proj.weight])  # both directions' (bias-free) in_proj
        zdt_rows = [k * width + i for k in (0, 1) for i in [*range(di), *range(di + cd, width)]]  # [z | dt] each
        xbc_rows = [k * width + di + i for k in (0, 1) for i in range(cd)]
        kinds = ["self_", "evader"] + ["teammate"] * (n_tokens - 2)
        columns = [SELF_SLICE, EVADER_SLICE] + [slice(TEAMMATES_START + TEAMMATE_DIM * j,
                                                      TEAMMATES_START + TEAMMATE_DIM * (j + 1)) for j in range(n_tokens - 2)]

        def per_token(rows: list[int]) -> Tensor:
            """Each token's in_proj rows as a map of v = [x r | r | present] (n_tokens, len(rows), d + 2 n_tokens)."""
            folds = {k: fold_projection(self.token_in[k], in_proj[rows], self.token_norm[k]) for k in self.token_in}
            out = in_proj.new_zeros(n_tokens, len(rows), d + 2 * n_tokens)
            for t, (kind, cols) in enumerate(zip(kinds, columns)):
                weight, bias, offset = folds[kind][:3]
                out[t, :, cols], out[t, :, d + t], out[t, :, d + n_tokens + t] = weight, bias, offset
            return out

        band = w.band.flatten(-2)  # (L_t, L_j, 2 · conv_dim)
        conv = (band[..., None] * per_token(xbc_rows)[None]).sum(1)  # Σ_j band[t, j] xBC_j as a map of v
        centre_w = in_proj.new_zeros(n_tokens, self.config.hidden, d)
        for t, (kind, cols) in enumerate(zip(kinds, columns)):
            centre_w[t, :, cols] = self.token_in[kind].weight - self.token_in[kind].weight.mean(0)
        centre_b = torch.cat([self.token_in[k].bias - self.token_in[k].bias.mean() for k in kinds])
        token_of_column = torch.zeros(n_tokens, d, dtype=in_proj.dtype, device=in_proj.device)
        for t, cols in enumerate(columns):
            token_of_column[t, cols] = 1.0
        return dict(bidirectional=w, tokens=torch.cat([per_token(zdt_rows).flatten(0, 1), conv.flatten(0, 1)]),
                    centre=(centre_w.flatten(0, 1), centre_b), columns=token_of_column,
                    eps=torch.tensor([self.token_norm[k].eps for k in kinds], dtype=in_proj.dtype),
                    out_proj=torch.cat([fwd.out_proj.weight, bwd.out_proj.weight], 1))

    def init_state(self, batch: int) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Episode-start state (conv_state, ssm_state, window, valid) for `batch` pursuers, zeros / False."""
        h, lw, dtype = self.config.hidden, self.config.window, self.trunk.weight.dtype
        if self.temporal is not None:
            conv, ssm = self.temporal.init_state(batch, dtype)
        else:  # no temporal branch: empty placeholders keep the step signature the same
            conv, ssm = torch.zeros(batch, 0, 1, dtype=dtype), torch.zeros(batch, 0, 1, 1, dtype=dtype)
        return conv, ssm, torch.zeros(batch, lw, 2 * h, dtype=dtype), torch.zeros(batch, lw, dtype=torch.bool)

    def step(self, obs: Tensor, conv_state: Tensor, ssm_state: Tensor, window: Tensor, valid: Tensor,
             teammate_mask: Tensor | None = None):
        """One control step for M pursuers: obs (M, D) and the state → μ, σ (M, 2) and the new state.

        teammate_mask (M, N − 1): real teammates first, padding after (the exported graph's input).
        """
        current, folded = None, self._folded(self._n_tokens(obs.shape[-1]))
        if self.temporal is not None:
            y, conv_state, ssm_state = self.temporal.step_mix(self._temporal_projection(obs, folded, teammate_mask),
                                                              conv_state, ssm_state)
            current = self.temporal.out_proj(y)
            window = torch.cat([window[:, 1:], self.fusion.keys_values(current)[:, None]], dim=1)
            valid = torch.cat([valid[:, 1:], torch.ones_like(valid[:, :1])], dim=1)
        query = self._query(obs, current, folded, teammate_mask)
        fused = query if self.temporal is None else query + self.fusion(query, window, valid)  # Eq. 3
        return *self._head(fused), conv_state, ssm_state, window, valid


def gaussian(mu: Tensor, sigma: Tensor, noise_std: float) -> torch.distributions.Normal:
    """The behaviour distribution N(μ, σ² + ν²): the policy's σ widened by the annealed exploration noise ν."""
    return torch.distributions.Normal(mu, torch.sqrt(sigma.square() + noise_std**2))


class TeamPolicy(nn.Module):
    """The pursuers' policies: one shared network (default) or one per pursuer."""

    def __init__(self, config: PolicyConfig = PolicyConfig(), shared: bool = True, n_pursuers: int = 2):
        super().__init__()
        self.config, self.shared, self.n_pursuers = config, shared, n_pursuers
        self.nets = nn.ModuleList([MambaPolicy(config) for _ in range(1 if shared else n_pursuers)])

    def _check(self, n: int) -> None:
        if not self.shared and n != self.n_pursuers:
            raise ValueError(f"per-pursuer policy was built for {self.n_pursuers} pursuers, got {n}")

    def forward(self, obs: Tensor, teammate_mask: Tensor | None = None,
                active: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """obs (B, N, T, D) → μ, σ (B, N, T, 2); the shared network runs all B·N trajectories in one call.

        teammate_mask (B, N, K) or (B, N, T, K), K = (D − 15) / 4, real teammates first: a batch of
        mixed team sizes, padded to one width (MambaPolicy.forward). N counts rows here, so padded
        pursuer rows are allowed; the caller ignores their outputs. active (B, N, T) bool: only these
        steps' outputs are wanted (MambaPolicy.forward).
        """
        b, n, t, d = obs.shape
        self._check(n)
        if self.shared:
            mask = None if teammate_mask is None else teammate_mask.flatten(0, 1)
            mu, sigma = self.nets[0](obs.reshape(b * n, t, d), mask, None if active is None else active.flatten(0, 1))
            return mu.reshape(b, n, t, 2), sigma.reshape(b, n, t, 2)
        outs = [net(obs[:, i], None if teammate_mask is None else teammate_mask[:, i],
                    None if active is None else active[:, i]) for i, net in enumerate(self.nets)]
        return torch.stack([o[0] for o in outs], 1), torch.stack([o[1] for o in outs], 1)

    def init_state(self, batch: int, n: int) -> list[tuple[Tensor, ...]]:
        """Per network, its step state; the shared network's covers all B·N pursuers (env-major)."""
        self._check(n)
        return [net.init_state(batch * n if self.shared else batch) for net in self.nets]

    def take_state(self, state: list[tuple[Tensor, ...]], envs: Tensor, n: int) -> list[tuple[Tensor, ...]]:
        """The step state of environments `envs` (indices into the B of `state`, repeats allowed), N = n."""
        if not self.shared:
            return [tuple(t[envs] for t in s) for s in state]
        rows = (envs[:, None] * n + torch.arange(n)).reshape(-1)  # env-major rows of the B·N pursuers
        return [tuple(t[rows] for t in state[0])]

    def step(self, obs: Tensor, state: list[tuple[Tensor, ...]]) -> tuple[Tensor, Tensor, list]:
        """obs (B, N, D) → μ, σ (B, N, 2) and the new state."""
        b, n, d = obs.shape
        self._check(n)
        if self.shared:
            mu, sigma, *new = self.nets[0].step(obs.reshape(b * n, d), *state[0])
            return mu.reshape(b, n, 2), sigma.reshape(b, n, 2), [tuple(new)]
        outs = [net.step(obs[:, i], *s) for i, (net, s) in enumerate(zip(self.nets, state))]
        return (torch.stack([o[0] for o in outs], 1), torch.stack([o[1] for o in outs], 1),
                [tuple(o[2:]) for o in outs])


# ---- policy files -------------------------------------------------------------------------
def save_policy(team: TeamPolicy, path: str | Path, **metadata) -> None:
    """Weights + architecture in one file (no optimiser state): what eval and the exporter load."""
    torch.save({"format": CHECKPOINT_FORMAT, "policy_config": dataclasses.asdict(team.config),
                "shared": team.shared, "n_pursuers": team.n_pursuers,
                "state_dict": team.state_dict(), "metadata": metadata}, path)


def load_policy(path: str | Path) -> TeamPolicy:
    """A TeamPolicy from a policy file or a training checkpoint; clear errors for anything else."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"policy file {str(path)!r} does not exist")
    try:
        data = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # truncated, not a torch file, …
        raise ValueError(f"policy file {str(path)!r} is not a readable checkpoint ({type(err).__name__}: {err})")
    if isinstance(data, dict) and "team" in data and "config" in data:  # a training checkpoint (magrpo.py)
        cfg = data["config"]
        data = {"format": CHECKPOINT_FORMAT, "policy_config": cfg.get("policy", {}), "shared": cfg.get("shared"),
                "n_pursuers": cfg.get("n_pursuers"), "state_dict": data["team"]}
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"policy file {str(path)!r} is not a {CHECKPOINT_FORMAT} checkpoint")
    try:
        team = TeamPolicy(PolicyConfig(**data["policy_config"]), data["shared"], data["n_pursuers"])
        team.load_state_dict(data["state_dict"])
    except (KeyError, TypeError, RuntimeError) as err:
        raise ValueError(f"policy file {str(path)!r} is corrupt or from another version: {err}")
    return team.eval()


class Episodes:
    """A TeamPolicy's step state over a batch of episodes, kept for the environments still playing only:
    an episode that has ended never resumes, so its rows leave the state and are not stepped again."""

    def __init__(self, team: TeamPolicy, batch: int, n_pursuers: int):
        self.team, self.n = team, n_pursuers
        self.envs = np.arange(batch)  # the environment of each row of the state, ascending
        self.state = team.init_state(batch, n_pursuers)

    def step(self, obs: Tensor, live: np.ndarray | None = None) -> tuple[np.ndarray, Tensor, Tensor]:
        """obs (B, N, D) of every environment, live (B,) bool (None: all) → the environments stepped
        and their μ, σ (E, N, 2)."""
        if live is not None and not live[self.envs].all():
            keep = np.flatnonzero(live[self.envs])
            self.state = self.team.take_state(self.state, torch.as_tensor(keep), self.n)
            self.envs = self.envs[keep]
        mu, sigma, self.state = self.team.step(obs[torch.as_tensor(self.envs)], self.state)
        return self.envs, mu, sigma

    def fork(self, envs: np.ndarray) -> "Episodes":
        """Episodes whose state is this one's for environments `envs` (repeats allowed; each still
        playing), as a new batch 0 … len(envs) − 1; this one is unchanged."""
        rows = np.searchsorted(self.envs, envs)
        if not np.array_equal(self.envs[np.minimum(rows, len(self.envs) - 1)], envs):
            raise ValueError("fork: some of these environments have finished their episodes")
        other = Episodes.__new__(Episodes)
        other.team, other.n, other.envs = self.team, self.n, np.arange(len(envs))
        other.state = self.team.take_state(self.state, torch.as_tensor(rows), self.n)
        return other


class LearnedPursuer:
    """A TeamPolicy behind the pursuer interface of sim/pursuers.py: deterministic actions μ.

    `act(obs, live)` steps only the environments still playing (`live`, as the world's ~done; evaluate's
    rollout passes it), the others get zero actions, which the world ignores."""

    steps_live_only = True  # act() takes `live` (models/evaluate.py pursuer_actions)

    def __init__(self, team: TeamPolicy, name: str = "m2grpo"):
        self.team, self.name, self.episodes = team, name, None
        self.observation = team.config.observation  # the layout the world must build for it

    def reset(self, batch_size: int) -> None:
        self.episodes = None  # built at the first act(), when N is known

    @torch.no_grad()
    def act(self, obs: np.ndarray, live: np.ndarray | None = None) -> np.ndarray:
        obs_t = torch.as_tensor(obs, dtype=torch.float32)
        if self.episodes is None:
            self.episodes = Episodes(self.team, obs_t.shape[0], obs_t.shape[1])
        envs, mu, _ = self.episodes.step(obs_t, live)
        actions = np.zeros((*obs.shape[:2], 2))
        actions[envs] = mu.numpy()
        return actions

    def fork(self, envs: np.ndarray) -> "LearnedPursuer":
        """A pursuer whose state is this one's for environments `envs` (repeats allowed), e.g. for
        the planner's copies of the world; this one is unchanged."""
        other = LearnedPursuer(self.team, self.name)
        if self.episodes is not None:
            other.episodes = self.episodes.fork(envs)
        return other
