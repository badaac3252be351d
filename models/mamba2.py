"""A Mamba2 layer in pure PyTorch: chunked SSD for whole sequences, an exact recurrent step.

Parameter names and shapes follow `mamba_ssm.modules.mamba2.Mamba2` with d_mlp = 0, so
a state dict can be checked against the reference:

    in_proj   Linear(d_model → [z | xBC | dt]),  z: d_inner, xBC: d_inner + 2·ngroups·d_state, dt: nheads
    conv1d    depthwise causal Conv1d over xBC, kernel d_conv, SiLU after it
    dt_bias   (nheads,)   Δ = softplus(dt + dt_bias)
    A_log     (nheads,)   A = −exp(A_log), computed in fp32
    D         (nheads,)   skip: y += D·x
    norm      gated RMSNorm: y·SiLU(z) first, then RMS-normalised in ngroups groups
    out_proj  Linear(d_inner → d_model)

Per head h (headdim P, state N; heads share B, C within a group), the SSM is

    h_t = exp(Δ_t A) h_{t−1} + Δ_t x_t B_tᵀ,    y_t = h_t C_t + D x_t.

`forward` evaluates it for a whole sequence with the chunked SSD algorithm (Dao & Gu
2024, "ssd_minimal" as in mamba2-minimal): within chunks as a masked matrix product,
between chunks as a short recurrence over chunk states. `step` advances one time step.
`bidirectional` runs a forward and a reversed layer over short sequences (one chunk) at once.
Both take and return the explicit state (conv_state (B, conv_dim, d_conv): the last
d_conv xBC inputs, oldest first; ssm_state (B, nheads, headdim, d_state)), so a
sequence can be split anywhere between the two paths. The step uses only ops that
export to ONNX (opset 17).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn


class RMSNormGated(nn.Module):
    """mamba_ssm's RMSNorm with a gate, norm_before_gate=False: RMSNorm(x · SiLU(z)) per group."""

    def __init__(self, d: int, group_size: int, eps: float = 1e-5):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(d))
        self.group_size = group_size
        self.eps = eps

    def forward(self, x: Tensor, z: Tensor) -> Tensor:
        x = x * F.silu(z)
        g = x.unflatten(-1, (-1, self.group_size))
        g = g * torch.rsqrt(g.pow(2).mean(-1, keepdim=True) + self.eps)
        return g.flatten(-2) * self.weight


def segsum(x: Tensor) -> Tensor:
    """Stable segment sums: out[..., i, j] = x[..., j+1] + … + x[..., i] for i ≥ j, −inf above the diagonal."""
    t = x.size(-1)
    x = x[..., None] + x.new_zeros(t)  # [..., i, j] = x[..., i]; a broadcast keeps ONNX shapes dynamic
    strict = torch.tril(torch.ones(t, t, dtype=torch.bool, device=x.device), diagonal=-1)
    x = torch.cumsum(x.masked_fill(~strict, 0.0), dim=-2)
    lower = torch.tril(torch.ones(t, t, dtype=torch.bool, device=x.device), diagonal=0)
    return x.masked_fill(~lower, -math.inf)


def ssd(x: Tensor, a: Tensor, b: Tensor, c: Tensor, chunk: int,
        initial_state: Tensor | None) -> tuple[Tensor, Tensor | None]:
    """Chunked SSD scan. x (B, L, H, P) already scaled by Δ, a = Δ·A (B, L, H), b, c (B, L, H, N),
    initial_state (B, H, P, N) → y (B, L, H, P) without the D skip, final state (B, H, P, N).

    initial_state None: start from zeros and skip the final state (a whole-trajectory pass that
    needs only the outputs); a sequence that is then one chunk needs only step 1 (nothing enters it
    from outside).

    A sequence shorter than `chunk` is one chunk; otherwise L is zero-padded up to a multiple
    of `chunk`: a padded step has a = 0 (no decay) and b = x = 0 (no input), so it leaves the
    state unchanged.
    """
    length = x.shape[1]
    chunk = min(chunk, length)
    pad = (-length) % chunk
    if pad:
        x, b, c = (F.pad(t, (0, 0, 0, 0, 0, pad)) for t in (x, b, c))
        a = F.pad(a, (0, 0, 0, pad))
    total = x.shape[1]
    # unflatten/flatten (not reshape with the batch size) keep the batch axis dynamic in ONNX.
    x, b, c = (t.unflatten(1, (total // chunk, chunk)) for t in (x, b, c))
    a = a.unflatten(1, (total // chunk, chunk)).permute(0, 3, 1, 2)  # (B, H, chunks, l)
    a_cum = torch.cumsum(a, dim=-1)
    # 1. within each chunk: y = (C Bᵀ ∘ L) x with the decay matrix L = exp(segsum(a)).
    decay = torch.exp(segsum(a))
    y_diag = torch.einsum("bclhn,bcshn,bhcls,bcshp->bclhp", c, b, decay, x)
    if initial_state is None and total == chunk:
        return y_diag.flatten(1, 2)[:, :length], None
    # 2. each chunk's contribution to the state at its end.
    decay_to_end = torch.exp(a_cum[..., -1:] - a_cum)
    states = torch.einsum("bclhn,bhcl,bclhp->bchpn", b, decay_to_end, x)
    # 3. recurrence over chunk boundaries, starting from the initial state.
    start = states[:, :1] * 0 if initial_state is None else initial_state[:, None]  # "* 0": a dynamic batch in ONNX
    states = torch.cat([start, states], dim=1)
    chunk_decay = torch.exp(segsum(F.pad(a_cum[..., -1], (1, 0))))  # (B, H, chunks+1, chunks+1)
    states = torch.einsum("bhzc,bchpn->bzhpn", chunk_decay, states)
    states, final = states[:, :-1], states[:, -1]
    # 4. the state entering each chunk, read out at every step of the chunk.
    y_off = torch.einsum("bclhn,bchpn,bhcl->bclhp", c, states, torch.exp(a_cum))
    y = (y_diag + y_off).flatten(1, 2)[:, :length]
    return y, (None if initial_state is None else final)


class Mamba2(nn.Module):
    """One Mamba2 mixer (d_mlp = 0), (B, L, d_model) → (B, L, d_model)."""

    def __init__(self, d_model: int, d_state: int = 16, d_conv: int = 4, expand: int = 2, headdim: int = 16,
                 ngroups: int = 1, chunk_size: int = 16, A_init_range=(1.0, 16.0), dt_min: float = 1e-3,
                 dt_max: float = 0.1, dt_init_floor: float = 1e-4, bias: bool = False, conv_bias: bool = True):
        super().__init__()
        self.d_model, self.d_state, self.d_conv = d_model, d_state, d_conv
        self.d_inner = expand * d_model
        if self.d_inner % headdim:
            raise ValueError(f"d_inner = {self.d_inner} is not a multiple of headdim = {headdim}")
        self.headdim, self.nheads, self.ngroups = headdim, self.d_inner // headdim, ngroups
        if self.nheads % ngroups:
            raise ValueError(f"nheads = {self.nheads} is not a multiple of ngroups = {ngroups}")
        self.chunk_size = chunk_size
        self.conv_dim = self.d_inner + 2 * ngroups * d_state
        self.in_proj = nn.Linear(d_model, self.d_inner + self.conv_dim + self.nheads, bias=bias)
        self.conv1d = nn.Conv1d(self.conv_dim, self.conv_dim, d_conv, groups=self.conv_dim, bias=conv_bias,
                                padding=d_conv - 1)
        # Δ initialised log-uniform in [dt_min, dt_max], stored through the inverse softplus.
        dt = torch.exp(torch.rand(self.nheads) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min))
        dt = dt.clamp(min=dt_init_floor)
        self.dt_bias = nn.Parameter(dt + torch.log(-torch.expm1(-dt)))
        self.A_log = nn.Parameter(torch.log(torch.empty(self.nheads).uniform_(*A_init_range)))
        self.D = nn.Parameter(torch.ones(self.nheads))
        self.norm = RMSNormGated(self.d_inner, group_size=self.d_inner // ngroups)
        self.out_proj = nn.Linear(self.d_inner, d_model, bias=bias)

    def init_state(self, batch: int, dtype=None, device=None) -> tuple[Tensor, Tensor]:
        """Zero (conv_state (B, conv_dim, d_conv), ssm_state (B, nheads, headdim, d_state))."""
        w = self.in_proj.weight
        kw = dict(dtype=dtype or w.dtype, device=device or w.device)
        return (torch.zeros(batch, self.conv_dim, self.d_conv, **kw),
                torch.zeros(batch, self.nheads, self.headdim, self.d_state, **kw))

    def zero_state_like(self, u: Tensor) -> tuple[Tensor, Tensor]:
        """init_state for u's batch (B, L, d_model), broadcast from u so an exported graph keeps B dynamic."""
        zero = u[:, 0, :1, None] * 0  # (B, 1, 1); u is finite
        conv_zeros, ssm_zeros = self.init_state(1, u.dtype, u.device)
        return zero + conv_zeros, zero[..., None] + ssm_zeros

    def _split(self, zxbcdt: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        return torch.split(zxbcdt, [self.d_inner, self.conv_dim, self.nheads], dim=-1)

    def _ssm_inputs(self, xbc: Tensor, dt: Tensor):
        """Split the conv output into x (…, H, P), B, C (…, H, N) with B, C shared per group; Δ and A."""
        x, b, c = torch.split(xbc, [self.d_inner, self.ngroups * self.d_state, self.ngroups * self.d_state], -1)
        x = x.unflatten(-1, (self.nheads, self.headdim))
        per_group = (self.ngroups, self.nheads // self.ngroups, self.d_state)  # group g serves heads g·H/G …
        b, c = (t.unflatten(-1, (self.ngroups, 1, self.d_state)).expand(*t.shape[:-1], *per_group).flatten(-3, -2)
                for t in (b, c))
        dt = F.softplus(dt + self.dt_bias)
        a = -torch.exp(self.A_log.float())  # fp32 as in the reference; promoted to the input's dtype below
        return x, b, c, dt, a

    def _causal_conv(self, xbc: Tensor) -> Tensor:
        """The depthwise conv over (B, conv_dim, d_conv − 1 + L) → (B, conv_dim, L) as d_conv shifted
        products: the same sums as F.conv1d, without its slow depthwise backward on CPU."""
        length = xbc.shape[-1] - self.d_conv + 1
        weight = self.conv1d.weight[:, 0]  # (conv_dim, d_conv)
        out = sum(xbc[..., k:k + length] * weight[:, k, None] for k in range(self.d_conv))
        return out if self.conv1d.bias is None else out + self.conv1d.bias[:, None]

    def forward(self, u: Tensor, state: tuple[Tensor, Tensor] | None = None,
                return_state: bool = True) -> tuple[Tensor, tuple[Tensor, Tensor] | None]:
        """Whole sequence u (B, L, d_model), L ≥ 1, from `state` (zeros if None) → y, final state
        (None with return_state=False, which lets a one-chunk sequence skip the state passing)."""
        y, new_state = self.mix(self.in_proj(u), state, return_state)
        return self.out_proj(y), new_state

    def mix(self, zxbcdt: Tensor, state: tuple[Tensor, Tensor] | None = None,
            return_state: bool = True) -> tuple[Tensor, tuple[Tensor, Tensor] | None]:
        """The layer between its two projections: in_proj's output [z | xBC | dt] (B, L, ·) → the gated,
        normalised y (B, L, d_inner) that out_proj reads, and the final state (as `forward`). A caller
        that folds in_proj into the layer before it, or averages y before out_proj, starts or ends here."""
        z, xbc, dt = self._split(zxbcdt)
        # Causal depthwise conv: prepend the last d_conv − 1 inputs held in the state (zeros without one).
        if state is None:
            xbc = F.pad(xbc.transpose(1, 2), (self.d_conv - 1, 0))  # (B, conv_dim, d_conv − 1 + L)
            ssm_state = self.zero_state_like(z)[1] if return_state else None  # None: no final state wanted
        else:
            conv_state, ssm_state = state
            xbc = torch.cat([conv_state[:, :, 1:], xbc.transpose(1, 2)], dim=-1)
        new_conv_state = xbc[:, :, -self.d_conv:]
        xbc = F.silu(self._causal_conv(xbc)).transpose(1, 2)
        x, b, c, dt, a = self._ssm_inputs(xbc, dt)
        y, new_ssm_state = ssd(x * dt[..., None], (dt * a).to(x.dtype), b, c, self.chunk_size, ssm_state)
        y = (y + x * self.D[:, None]).flatten(-2)
        return self.norm(y, z), ((new_conv_state, new_ssm_state) if return_state else None)

    def step(self, u: Tensor, conv_state: Tensor, ssm_state: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """One time step u (B, d_model) → y (B, d_model), new conv_state, new ssm_state."""
        y, conv_state, ssm_state = self.step_mix(self.in_proj(u), conv_state, ssm_state)
        return self.out_proj(y), conv_state, ssm_state

    def step_mix(self, zxbcdt: Tensor, conv_state: Tensor, ssm_state: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """`mix` for one time step: in_proj's output (B, ·) → y (B, d_inner) before out_proj, new states."""
        z, xbc, dt = self._split(zxbcdt)
        conv_state = torch.cat([conv_state[:, :, 1:], xbc[:, :, None]], dim=-1)
        xbc = (conv_state * self.conv1d.weight[:, 0]).sum(-1)
        if self.conv1d.bias is not None:
            xbc = xbc + self.conv1d.bias
        x, b, c, dt, a = self._ssm_inputs(F.silu(xbc), dt)
        decay = torch.exp(dt * a).to(x.dtype)  # (B, H)
        ssm_state = ssm_state * decay[..., None, None] + (dt[..., None] * x)[..., None] * b[:, :, None, :]
        y = (ssm_state * c[:, :, None, :]).sum(-1) + x * self.D[:, None]  # h C (a broadcast product: see `bidirectional`)
        return self.norm(y.flatten(-2), z), conv_state, ssm_state


# up to this many tokens `bidirectional` mixes them in L multiply-adds, beyond it in one batched product
# (faster for each, measured: docs/benchmarks.md, "Training throughput")
FEW_TOKENS = 4


def _band(weight: Tensor, lag: Tensor) -> Tensor:
    """A depthwise conv's taps (C, K) as an (L, L, C) matrix: [t, j] = weight[:, K − 1 + lag[t, j]] where that
    tap exists, else 0 — so out[t] = Σ_j band[t, j] x[j]."""
    k = weight.shape[1]
    tap = k - 1 + lag
    exists = (tap >= 0) & (tap < k)
    return weight.T[tap.clamp(0, k - 1)] * exists[..., None]


@dataclass(frozen=True)
class BidirectionalWeights:
    """What `bidirectional` reads of a forward and a reversed Mamba2 layer for sequences of L tokens (weight-only,
    so a caller stepping many times on unchanged weights may keep it); index 0 forward, 1 backward."""

    d_inner: int
    d_state: int
    ngroups: int
    headdim: int
    eps: float
    tokens: int  # L
    band: Tensor  # (L_t, L_j, 2, conv_dim): the depthwise convs over the tokens, forward causal, backward anti-causal
    conv_bias: Tensor | None  # (2, conv_dim)
    dt_bias: Tensor  # (2, nheads)
    a: Tensor  # (2, nheads): A = −exp(A_log)
    d: Tensor  # (2, nheads)
    norm_weight: Tensor  # (2, d_inner)
    member: Tensor  # (2, L_k, L_t, L_s): a_k counts in the segment from s to t (forward s < k ≤ t, backward t ≤ k < s)
    reach: Tensor  # (2, L_t, L_s): token s reaches token t (forward s ≤ t, backward s ≥ t)


def bidirectional_weights(forward: Mamba2, backward: Mamba2, length: int) -> BidirectionalWeights:
    """The two layers' parameters as `bidirectional` reads them for `length`-token sequences."""
    layers = (forward, backward)
    t = torch.arange(length, device=forward.D.device)
    lag = t[None, :] - t[:, None]  # [t, j] = j − t
    k, tt, ss = t[:, None, None], t[None, :, None], t[None, None, :]
    dtype = forward.D.dtype
    return BidirectionalWeights(
        forward.d_inner, forward.d_state, forward.ngroups, forward.headdim, forward.norm.eps, length,
        band=torch.stack([_band(forward.conv1d.weight[:, 0], lag), _band(backward.conv1d.weight[:, 0], -lag)], 2),
        conv_bias=None if forward.conv1d.bias is None else torch.stack([m.conv1d.bias for m in layers]),
        dt_bias=torch.stack([m.dt_bias for m in layers]),
        a=-torch.exp(torch.stack([m.A_log.float() for m in layers])).to(dtype),
        d=torch.stack([m.D for m in layers]), norm_weight=torch.stack([m.norm.weight for m in layers]),
        member=torch.stack([(ss < k) & (k <= tt), (tt <= k) & (k < ss)]).to(dtype),
        reach=torch.stack([ss[0] <= tt[0], ss[0] >= tt[0]]).to(dtype))


def bidirectional(w: BidirectionalWeights, z: Tensor, conv: Tensor, dt: Tensor, present: Tensor) -> Tensor:
    """BiMamba2 over sequences of a few tokens: the forward layer over the tokens in order and the
    backward one over the present tokens in reverse, in one pass (w: `bidirectional_weights`).

    Inputs per token and direction, (B, L, 2, ·): z and dt of in_proj's output and `conv`, the
    depthwise convolutions of its xBC over the tokens, Σ_j w.band[t, j] xBC_j, with absent tokens'
    xBC taken as 0 (the caller folds it into its projection). present (B, L) 0/1, present tokens first.
    Returns y (B, L, 2, d_inner), what each direction's out_proj reads, at each token's own position
    (rows of absent tokens are not meaningful).

    The reversed scan is computed as the anti-causal scan of the tokens in their own order: the conv
    reads tokens t … t + K − 1, the SSM carries token s into every t ≤ s, and absent tokens (after the
    present ones) enter as zeros, as the reversed sequence's start padding would. The whole sequence
    is one SSD chunk: y = (C Bᵀ ∘ L) Δx + D x per direction (`ssd` step 1), with C Bᵀ formed per
    group and the decays L from segment sums of ΔA taken in each direction. Products over the short
    token axes are broadcasts or, up to FEW_TOKENS tokens, multiply-adds: a batched matmul of many tiny
    matrices is slow on CPU.
    """
    di, ds, ng = w.d_inner, w.d_state, w.ngroups
    nh = w.dt_bias.shape[-1]
    if w.conv_bias is not None:
        conv = conv + w.conv_bias
    x, b, c = torch.split(F.silu(conv), [di, ng * ds, ng * ds], dim=-1)
    keep = present[:, :, None, None, None].to(x.dtype)
    x = x.unflatten(-1, (nh, w.headdim)) * keep  # (B, L, 2, H, P); absent tokens carry nothing
    b, c = (v.unflatten(-1, (ng, ds)) for v in (b, c))  # (B, L, 2, G, N)
    dt = F.softplus(dt + w.dt_bias)  # (B, L, 2, H)
    segments = torch.einsum("bkdh,dkts->btsdh", dt * w.a, w.member)  # Σ ΔA over each segment (B, L_t, L_s, 2, H)
    decay = torch.exp(segments) * w.reach.permute(1, 2, 0)[..., None]
    cb = (c[:, :, None] * b[:, None, :]).sum(-1)  # C_t·B_s per group (B, L_t, L_s, 2, G)
    gain = (cb[..., None] * (decay * dt[:, None]).unflatten(-1, (ng, nh // ng))).flatten(-2)  # (B, L_t, L_s, 2, H)
    if w.tokens <= FEW_TOKENS:  # y_t = Σ_s gain[t, s] x_s + D x_t as L multiply-adds, in x's own layout
        y = x * w.d[..., None]
        for s in range(w.tokens):
            y = torch.addcmul(y, gain[:, :, s, ..., None], x[:, s:s + 1])
    else:  # one batched product over the token axes
        y = gain.permute(0, 3, 4, 1, 2) @ x.permute(0, 2, 3, 1, 4)  # (B, 2, H, L_t, P)
        y = y.permute(0, 3, 1, 2, 4) + x * w.d[..., None]  # (B, L, 2, H, P)
    y = y.flatten(-2) * F.silu(z)  # the gated RMSNorm of each direction
    groups = y.unflatten(-1, (ng, di // ng))
    return (groups * torch.rsqrt(groups.pow(2).mean(-1, keepdim=True) + w.eps)).flatten(-2) * w.norm_weight
