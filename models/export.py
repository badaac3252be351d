"""Export a trained policy as a lean recurrent ONNX step graph with a model card (`shark-policy export`).

The graph is one control step of one pursuer network (models/policy.py `MambaPolicy.step`,
same numbers) on the observation split into tokens — self (M, 6), evader (M, 9), teammates
(M, 5, 4) with a teammate mask (M, 5), real teammates first — and one flat recurrent state
row per pursuer (M, S), zeros at an episode's start. The batch axis M is dynamic; every other
shape is static, so the graph does no shape arithmetic per step.

`StepGraph` is written for the graph, not for training: onnxruntime spends ~0.4 µs per kernel
at batch 1 whatever it computes, so it has few (99 after onnxruntime's own optimisation). The
weights are folded in float64: one product of the raw inputs feeds every branch (temporal_in
into the Mamba2 in_proj, the conv taps into it, the tokens' LayerNorm spreads); the relational
tokens' masked projections and the depthwise conv over them are one product whose rows come
out in the layouts the scan reads; the BiMamba2 over the 7 tokens is one masked quadratic form
per direction (the backward scan anti-causal, so no token reversal); 1/√d goes into the query
and the attention and fusion outputs into the trunk. The attention caches each step's key and
value (one new row per step, not the whole window recomputed). docs/export.md lists it all.

The state row, oldest first in each part:

    window   L rows of [key (h) | 1 (the slot holds a step of this episode, 0 before) | value (h)]
    conv     the temporal Mamba2's causal conv as d_conv − 1 partial sums (conv_dim each): part j is
             what the inputs so far add to the conv output j steps ahead, so a step is one Add
    ssm      the temporal Mamba2's SSM state, (d_state, d_inner): the layout its update broadcasts in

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
import torch.nn.functional as F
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
            net.step(torch.zeros(1, TEAMMATES_START + TEAMMATE_DIM * slots), *start,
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


def _f(t: torch.Tensor) -> torch.Tensor:
    return t.detach().double()


class _SumOfSquares(torch.autograd.Function):
    """Σ x² over `axes` (the last by default), kept: one ReduceSumSquare kernel in the graph, not Mul + ReduceMean."""

    @staticmethod
    def forward(ctx, x, axes=(-1,), keepdim=True):
        return (x * x).sum(axes, keepdim=keepdim)

    @staticmethod
    def symbolic(g, x, axes=(-1,), keepdim=True):
        return g.op("ReduceSumSquare", x, axes_i=list(axes), keepdims_i=int(keepdim))


def _root_sum_square(x: torch.Tensor, eps: float, axes=(-1,), keepdim=True) -> torch.Tensor:
    """sqrt(Σ x² + eps) over `axes`; an RMSNorm's √n goes into the weights that follow."""
    squares = _SumOfSquares.apply(x, axes, keepdim)
    return torch.sqrt(squares + eps if eps else squares)


class StepGraph(nn.Module):
    """One control step of a MambaPolicy, weights folded (float64, then cast), on one flat state row per pursuer."""

    def __init__(self, net: MambaPolicy, slots: int = TEAMMATE_SLOTS):
        super().__init__()
        c = net.config
        self.config, self.slots = c, slots
        h, lw = c.hidden, c.window
        self.has_temporal = net.temporal is not None
        self.has_relational = net.relational is not None
        self.mlp = c.backbone == "mlp"
        self.uses_mean = self.has_temporal or self.mlp  # the 19 summary features, not just self and evader
        # the input product reads [self | evader | teammate mean if used | the teammate slots if relational]
        n_in = TEAMMATES_START + TEAMMATE_DIM * (self.uses_mean + self.has_relational * slots)
        trunk_w, trunk_b = _f(net.trunk.weight), _f(net.trunk.bias)
        self._keep("head_w", torch.cat([_f(net.mu.weight), _f(net.sigma.weight)]))  # (4, h)
        self._keep("head_b", torch.cat([_f(net.mu.bias), _f(net.sigma.bias)]))
        self.alpha, self.eta = c.alpha, c.eta
        self.kv_width = 2 * h + 1
        # one product of the raw inputs feeds every branch: its blocks, in order
        in_w, in_b, self.in_sizes = [], [], []

        def project(weight, bias):  # weight over [self | evader | mean] or over all the columns
            in_w.append(weight if weight.shape[1] == n_in else F.pad(weight, (0, n_in - weight.shape[1])))
            in_b.append(bias)
            self.in_sizes.append(weight.shape[0])

        sizes = []
        if self.mlp:
            l1, l2 = net.mlp[0], net.mlp[2]
            project(_f(l1.weight), _f(l1.bias))
            self._keep("mlp2_w", _f(l2.weight))
            self._keep("mlp2_b", _f(l2.bias))
            self._keep("trunk_w", trunk_w)
            self._keep("trunk_b", trunk_b)
        if self.has_temporal:
            m = net.temporal
            self.tm = dict(d_inner=m.d_inner, conv_dim=m.conv_dim, d_conv=m.d_conv, nheads=m.nheads,
                           headdim=m.headdim, d_state=m.d_state)
            di, cd, nh, ds, k = m.d_inner, m.conv_dim, m.nheads, m.d_state, m.d_conv
            if m.ngroups != 1:
                raise ValueError(f"the step graph supports ngroups = 1, got {m.ngroups}")
            if k < 3:
                raise ValueError(f"the step graph needs d_conv ≥ 3, got {k}")
            # u = W_tin x + b_tin; [z, xbc, dt] = W_in u. The causal conv (taps w_0 … w_{k−1}, w_{k−1} on the
            # current input) carries partial sums: P_j, j = 1 … k − 1, is what the inputs so far add to the
            # output j steps ahead, so a step is out = w_{k−1} xbc + b + P_1 and P_j ← w_{k−1−j} xbc + P_{j+1}.
            w_tin, b_tin = _f(net.temporal_in.weight), _f(net.temporal_in.bias)
            wz, wx, wdt = torch.split(_f(m.in_proj.weight), [di, cd, nh])
            conv_w, conv_b = _f(m.conv1d.weight)[:, 0], _f(m.conv1d.bias)  # (cd, k)
            taps = [conv_w[:, j:j + 1] * wx for j in range(k - 1, -1, -1)]  # current input's tap first
            per_channel = torch.arange(di) // m.headdim  # dt of each channel's head: one Δ per channel
            blocks = [(wz, 0.0), (torch.cat(taps[:-1]), F.pad(conv_b, (0, (k - 2) * cd))), (taps[-1], 0.0),
                      (wdt[per_channel], _f(m.dt_bias)[per_channel])]  # z | the k − 1 newer taps | tap 0 | Δ
            for w, b in blocks:
                project(w @ w_tin, w @ b_tin + b)
            self._keep("t_A", -torch.exp(_f(m.A_log))[per_channel])
            self._keep("t_D", _f(m.D)[per_channel])
            self.t_eps = di * m.norm.eps
            # current = W_out (norm weight ∘ n) with n = √di · y / sqrt(Σ y² + di·eps); kv row = [k | 1 | v]
            w_out = _f(m.out_proj.weight) * _f(m.norm.weight) * math.sqrt(di)  # (h, di)
            att = net.fusion
            d = h // att.heads
            cols = [_f(att.k.weight) @ w_out, torch.zeros(1, di, dtype=torch.float64), _f(att.v.weight) @ w_out]
            bias = [_f(att.k.bias), torch.ones(1, dtype=torch.float64), _f(att.v.bias)]
            if not self.has_relational:  # the query and the trunk read the current temporal feature
                cols += [_f(att.q.weight) @ w_out / math.sqrt(d), trunk_w @ w_out]
                bias += [_f(att.q.bias) / math.sqrt(d), trunk_b + trunk_w @ _f(att.out.bias)]
            self._keep("kv_w", torch.cat(cols))
            self._keep("kv_b", torch.cat(bias))
            head_of = torch.arange(h) // d
            self._keep("heads", (head_of[:, None] == torch.arange(att.heads)[None, :]).double())  # (h, H)
            self._keep("att_out_w", trunk_w @ _f(att.out.weight))  # attention output straight into the trunk
            sizes = [self.kv_width, (lw - 1) * self.kv_width, (k - 1) * cd, ds * di]
        self.state_sizes = sizes
        if self.has_relational:
            project(*self._fold_relational(net, trunk_w, trunk_b, n_in))
        self._keep("in_w", torch.cat(in_w))
        self._keep("in_b", torch.cat(in_b))

    def _keep(self, name: str, tensor: torch.Tensor) -> None:
        self.register_buffer(name, tensor.contiguous(), persistent=False)

    def _fold_relational(self, net: MambaPolicy, trunk_w: torch.Tensor, trunk_b: torch.Tensor, n_in: int):
        """Keep the relational branch's folded weights; returns the token spreads' block of the input product."""
        c = self.config
        h = c.hidden
        fwd, bwd = net.relational, net.relational_reversed
        self.rm = dict(d_inner=fwd.d_inner, conv_dim=fwd.conv_dim, nheads=fwd.nheads, headdim=fwd.headdim,
                       d_state=fwd.d_state, d_conv=fwd.d_conv)
        di, cd, nh, k = fwd.d_inner, fwd.conv_dim, fwd.nheads, fwd.d_conv
        n_tok, width = 2 + self.slots, di + cd + nh
        # Token t = LayerNorm(W x_t + b)·γ + β, then each direction's in_proj W_in (bias-free). With the
        # centred u = C (W x_t + b), C = I − 11ᵀ/h, LayerNorm(W x_t + b) = u / s_t, s_t = sqrt(mean u² + eps):
        #     in_proj(token t) = (W_in diag(γ) C W) x_t r_t + (W_in diag(γ) C b) r_t + W_in β · present_t
        # with r_t = present_t / s_t (0 for a padded slot), so the masked projections of all the tokens, and
        # the depthwise conv over them, are one linear map of v = [x_t r_t | r_t | present_t]: one product.
        first = TEAMMATES_START + TEAMMATE_DIM * self.uses_mean  # where the teammate slots start in the input
        cols = [range(0, 6), range(6, TEAMMATES_START)] + [
            range(first + TEAMMATE_DIM * j, first + TEAMMATE_DIM * (j + 1)) for j in range(self.slots)]
        kinds = ["self_", "evader"] + ["teammate"] * self.slots
        n_v = n_in + 2 * n_tok
        centre = torch.eye(h, dtype=torch.float64) - 1.0 / h
        # s_t² = mean u² + eps = ‖A [x_t; 1]‖² / h + eps with A = [C W | C b] (h × (n + 1)): the same as
        # ‖R [x_t; 1]‖² / h + (√eps)² for R = Λ^½ Vᵀ from AᵀA = V Λ Vᵀ: n + 1 ≤ 10 rows per token instead of
        # h, and a constant row √eps
        self.spread_rows = 2 + max(len(where) for where in cols)
        spread_w = torch.zeros(n_tok * self.spread_rows, n_in, dtype=torch.float64)
        spread_b = torch.zeros(n_tok * self.spread_rows, dtype=torch.float64)
        rows = torch.zeros(2, n_tok, width, n_v, dtype=torch.float64)  # per direction and token: its in_proj
        spread_of = torch.zeros(n_tok, n_in, dtype=torch.float64)  # r_t onto token t's input columns
        for t, (kind, where) in enumerate(zip(kinds, cols)):
            w, b = centre @ _f(net.token_in[kind].weight), centre @ _f(net.token_in[kind].bias)
            a = torch.cat([w, b[:, None]], 1)
            eigenvalues, vectors = torch.linalg.eigh(a.T @ a)
            root = (eigenvalues.clamp(min=0.0) / h).sqrt()[:, None] * vectors.T  # Σ (root [x; 1])² = mean u²
            spread_rows = slice(t * self.spread_rows, t * self.spread_rows + len(root))
            spread_w[spread_rows, list(where)] = root[:, :-1]
            spread_b[spread_rows] = root[:, -1]
            spread_b[(t + 1) * self.spread_rows - 1] = math.sqrt(net.token_norm[kind].eps)
            spread_of[t, list(where)] = 1.0
            norm = net.token_norm[kind]
            for d, m in enumerate((fwd, bwd)):
                w_in = _f(m.in_proj.weight)
                g = w_in * _f(norm.weight)
                rows[d, t, :, list(where)] = g @ w
                rows[d, t, :, n_in + t] = g @ b
                rows[d, t, :, n_in + n_tok + t] = w_in @ _f(norm.bias) + F.pad(_f(m.dt_bias), (di + cd, 0))
        self._keep("spread_of", spread_of)
        # the depthwise conv over tokens: forward causal (tap j reads token i − (k − 1 − j)), backward
        # anti-causal (token i + (k − 1 − j)); padded slots enter as zeros
        tokens = torch.zeros(2, n_tok, width, n_v, dtype=torch.float64)
        tokens[:, :, :di], tokens[:, :, di + cd:] = rows[:, :, :di], rows[:, :, di + cd:]
        bias = torch.zeros(2, n_tok, width, dtype=torch.float64)
        for d, m in enumerate((fwd, bwd)):
            taps = _f(m.conv1d.weight)[:, 0]  # (cd, k)
            bias[d, :, di:di + cd] = _f(m.conv1d.bias)
            for i in range(n_tok):
                for j in range(k):
                    src = i - (k - 1 - j) if d == 0 else i + (k - 1 - j)
                    if 0 <= src < n_tok:
                        tokens[d, i, di:di + cd] += taps[:, j:j + 1] * rows[d, src, di:di + cd]
        # rows in the layouts the scan reads: [z | x] (direction, head, token, 2·headdim), [B | C]
        # (direction, token, 2·d_state), Δ (direction, head, token)
        p, ds = fwd.headdim, fwd.d_state
        d_, h_, t_, q_ = torch.meshgrid(*(torch.arange(n) for n in (2, nh, n_tok, 2 * p)), indexing="ij")
        zx = (d_ * n_tok + t_) * width + torch.where(q_ < p, 0, di - p) + h_ * p + q_
        d_, t_, q_ = torch.meshgrid(*(torch.arange(n) for n in (2, n_tok, 2 * ds)), indexing="ij")
        bc = (d_ * n_tok + t_) * width + 2 * di + q_
        d_, h_, t_ = torch.meshgrid(*(torch.arange(n) for n in (2, nh, n_tok)), indexing="ij")
        delta = (d_ * n_tok + t_) * width + di + cd + h_
        order = torch.cat([zx.reshape(-1), bc.reshape(-1), delta.reshape(-1)])
        self.tok_sizes = [zx.numel(), bc.numel(), delta.numel()]
        self._keep("tok_w", tokens.reshape(2 * n_tok * width, n_v)[order])
        self._keep("tok_b", bias.reshape(-1)[order])
        eye = torch.eye(n_tok, dtype=torch.float64)
        self._keep("r_D", torch.stack([_f(m.D) for m in (fwd, bwd)])[:, :, None, None] * eye)  # (2,H,T,T): D x skip
        # segment sums in one product: seg[i, j] = Σ_k a_k over the tokens that carry token j into
        # token i (j < k ≤ i forward, i ≤ k < j backward); where j does not reach i the segment is
        # empty (exp 1) and a 0/1 mask after exp zeroes it: onnxruntime's Exp takes ~8× as long on −inf
        lower = torch.tril(torch.ones(n_tok, n_tok, dtype=torch.float64))
        reach = torch.stack([lower, lower.T])  # [d, i, j]: token j reaches token i
        cum = torch.stack([lower.T, lower])  # cum_i = Σ_k a_k cum[d][k, i]
        seg = (cum[:, :, :, None] - cum[:, :, None, :]) * reach[:, None]  # [d, k, i, j]
        # with A folded in, per (direction, head): Δ (M, 2·H·T) → segment sums (M, 2·H·T·T) in one 2-D product
        a = torch.stack([-torch.exp(_f(m.A_log)) for m in (fwd, bwd)])  # (2, H)
        blocks = [a[d, hd] * seg[d].reshape(n_tok, n_tok * n_tok) for d in range(2) for hd in range(nh)]
        self._keep("r_seg", torch.block_diag(*blocks))
        self._keep("r_reach", reach[:, None])  # (2, 1, T, T)
        self.r_eps = di * fwd.norm.eps
        # F_rel = W_rel [pool_f; pool_b], each direction's norm weight and RMSNorm's √di folded into its out_proj
        w_rel = torch.cat([_f(m.out_proj.weight) * _f(m.norm.weight) for m in (fwd, bwd)], 1) * math.sqrt(di)
        if self.has_temporal:
            att = net.fusion
            d = h // att.heads
            self._keep("q_w", _f(att.q.weight) @ w_rel / math.sqrt(d))
            self._keep("q_b", _f(att.q.bias) / math.sqrt(d))
            self._keep("trunk_w", torch.cat([trunk_w @ w_rel, _f(self.att_out_w)], 1))
            self._keep("trunk_b", trunk_b + trunk_w @ _f(att.out.bias))
        else:
            self._keep("trunk_w", trunk_w @ w_rel)
            self._keep("trunk_b", trunk_b)
        return spread_w, spread_b

    # ---- the graph ------------------------------------------------------------------
    @staticmethod
    def _silu(x):
        return x * torch.sigmoid(x)

    def forward(self, self_obs, evader_obs, teammates, teammate_mask, state):
        w = teammate_mask.to(self_obs.dtype)  # (M, K)
        inputs = [self_obs, evader_obs]
        if self.uses_mean:
            inputs.append(((w / w.sum(-1, keepdim=True)).unsqueeze(-1) * teammates).sum(1))
        if self.has_relational:
            inputs.append(teammates.reshape(-1, self.slots * TEAMMATE_DIM))
        inputs = torch.cat(inputs, -1)
        parts = list(torch.split(F.linear(inputs, self.in_w, self.in_b), self.in_sizes, -1))
        if self.mlp:
            hid = self._silu(F.linear(self._silu(parts.pop(0)), self.mlp2_w, self.mlp2_b))
            trunk = F.linear(hid, self.trunk_w, self.trunk_b)
        elif self.has_temporal:
            t = self.tm
            di, cd, ds = t["d_inner"], t["conv_dim"], t["d_state"]
            kv_drop, kv_keep, carried, ssm = torch.split(state, self.state_sizes, -1)
            z, taps, newest, dt = (parts.pop(0) for _ in range(4))
            summed = taps + carried  # [conv pre-activation | the carried partial sums, moved on by one]
            conv, carried = torch.split(summed, [cd, (t["d_conv"] - 2) * cd], -1)
            x, b, cc = torch.split(self._silu(conv.unsqueeze(1)), [di, ds, ds], -1)  # rows (M, 1, ·)
            dt = F.softplus(dt).unsqueeze(1)  # each channel's head's Δ
            # the SSM state as (M, d_state, d_inner): h ← exp(Δ A) h + B ⊗ Δ x, y = C h + D x
            ssm = ssm.reshape(-1, ds, di) * torch.exp(dt * self.t_A) + b.reshape(-1, ds, 1) * (x * dt)
            y = (torch.matmul(cc, ssm) + x * self.t_D).reshape(-1, di) * self._silu(z)
            row = F.linear(y / _root_sum_square(y, self.t_eps), self.kv_w, self.kv_b)
            kvw = self.kv_width
            kv_row = row if self.has_relational else row[:, :kvw]
            new_state = [kv_keep, kv_row, carried, newest, ssm.reshape(-1, ds * di)]
            kv = torch.cat(new_state[:2], -1).reshape(-1, self.config.window, kvw)
            h = self.config.hidden
            keys, valid, values = torch.split(kv, [h, 1, h], -1)
            if self.has_relational:
                pooled = self._relational(inputs, parts.pop(0), w)
                query = F.linear(pooled, self.q_w, self.q_b)
            else:
                query, trunk_cur = torch.split(row[:, kvw:], [h, h], -1)
            scores = torch.matmul(keys, query.unsqueeze(-1) * self.heads) + torch.log(valid)  # (M, L, H)
            weights = torch.matmul(scores.softmax(1), self.heads.T)  # (M, L, h)
            attended = (weights * values).sum(1)
            if self.has_relational:
                trunk = F.linear(torch.cat([pooled, attended], -1), self.trunk_w, self.trunk_b)
            else:
                trunk = trunk_cur + F.linear(attended, self.att_out_w)
        else:
            trunk = F.linear(self._relational(inputs, parts.pop(0), w), self.trunk_w, self.trunk_b)
        head = F.linear(self._silu(trunk), self.head_w, self.head_b)
        mu, sigma = torch.split(head, [2, 2], -1)
        next_state = torch.cat(new_state, -1) if self.has_temporal else state
        return torch.tanh(mu) * self.alpha, F.softplus(sigma) + self.eta, next_state

    def _relational(self, inputs, centred, w):
        """The pooled outputs of both directions' BiMamba2 over the 7 tokens (M, 2·d_inner)."""
        r = self.rm
        di, nh, p, ds = r["d_inner"], r["nheads"], r["headdim"], r["d_state"]
        n_tok = 2 + self.slots
        present = F.pad(w, (2, 0), value=1.0)  # (M, T): self, evader, real teammates
        spread = _root_sum_square(centred.reshape(-1, n_tok, self.spread_rows), 0.0, keepdim=False)
        scale = present / spread
        v = torch.cat([inputs * torch.matmul(scale, self.spread_of), scale, present], -1)
        zx, bc, dt = torch.split(F.linear(v, self.tok_w, self.tok_b), self.tok_sizes, -1)
        z, x = torch.split(self._silu(zx.reshape(-1, 2, nh, n_tok, 2 * p)), [p, p], -1)  # (M, 2, H, T, P)
        b, cc = torch.split(self._silu(bc.reshape(-1, 2, 1, n_tok, 2 * ds)), [ds, ds], -1)  # (M, 2, 1, T, N)
        present = present.reshape(-1, 1, 1, n_tok, 1)
        x = x * present  # a padded token carries nothing into the real ones (nor does Δ·x of one)
        dt = F.softplus(dt)  # (M, 2·H·T)
        decay = torch.exp(torch.matmul(dt, self.r_seg)).reshape(-1, 2, nh, n_tok, n_tok)
        dt = dt.reshape(-1, 2, nh, 1, n_tok)  # (M, 2, H, 1, T_j)
        cb = torch.matmul(cc, b.transpose(-1, -2)) * self.r_reach  # (M, 2, 1, T_i, T_j), 0 where j misses i
        gain = decay * cb * dt + self.r_D
        gated = torch.matmul(gain, x) * z  # (M, 2, H, T, P)
        # the token average of the RMS-normalised outputs: 1/rms folded into the averaging weights
        rms = _root_sum_square(gated, self.r_eps, axes=(2, 4))  # (M, 2, 1, T, 1)
        share = (present / (present.sum(3, keepdim=True) * rms)).transpose(-1, -2)  # 1 / (tokens · rms)
        return torch.matmul(share, gated).reshape(-1, 2 * di)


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
