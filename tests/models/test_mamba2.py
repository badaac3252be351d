"""The Mamba2 layer: recurrent step == chunked parallel pass; parameter layout of mamba_ssm."""

import pytest
import torch

from sharkswarm.models.mamba2 import Mamba2

torch.set_num_threads(1)


def make(dtype, **kw):
    torch.manual_seed(0)
    layer = Mamba2(d_model=8, d_state=4, d_conv=4, expand=2, headdim=4, chunk_size=4, **kw).to(dtype)
    with torch.no_grad():  # make every parameter matter (defaults leave D = 1, norm = 1, dt small)
        for p in layer.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return layer


def random_state(layer, batch, dtype):
    conv, ssm = layer.init_state(batch, dtype)
    return torch.randn_like(conv), torch.randn_like(ssm)


def stepped(layer, u, state):
    conv, ssm = state
    ys = []
    for t in range(u.shape[1]):
        y, conv, ssm = layer.step(u[:, t], conv, ssm)
        ys.append(y)
    return torch.stack(ys, 1), (conv, ssm)


@pytest.mark.parametrize("dtype,tol", [(torch.float64, 1e-10), (torch.float32, 1e-5)])
@pytest.mark.parametrize("length", [1, 3, 4, 7, 13])  # shorter than d_conv, one chunk, not a multiple of it
@pytest.mark.parametrize("ngroups", [1, 2])
@pytest.mark.parametrize("initial", ["zero", "random"])
def test_step_matches_parallel(dtype, tol, length, ngroups, initial):
    layer = make(dtype, ngroups=ngroups)
    u = torch.randn(3, length, 8, dtype=dtype)
    state = layer.init_state(3, dtype) if initial == "zero" else random_state(layer, 3, dtype)
    with torch.no_grad():
        y_par, (conv_p, ssm_p) = layer(u, state)
        y_rec, (conv_r, ssm_r) = stepped(layer, u, state)
    assert y_par.dtype == dtype
    for a, b in ((y_par, y_rec), (conv_p, conv_r), (ssm_p, ssm_r)):
        assert (a - b).abs().max().item() <= tol * max(1.0, b.abs().max().item())


def test_split_sequence_continues_state():
    layer = make(torch.float64, ngroups=2)
    u = torch.randn(2, 11, 8, dtype=torch.float64)
    with torch.no_grad():
        y_all, state_all = layer(u)
        y_a, state_a = layer(u[:, :5])
        y_b, state_b = layer(u[:, 5:], state_a)
    assert torch.allclose(torch.cat([y_a, y_b], 1), y_all, atol=1e-10)
    assert torch.allclose(state_b[1], state_all[1], atol=1e-10)


def test_gradients_flow_through_parallel_pass():
    layer = make(torch.float32)
    layer(torch.randn(2, 9, 8))[0].square().sum().backward()
    for name, p in layer.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name


def test_mamba_ssm_parameter_layout():
    d_model, d_state, d_conv, expand, headdim, ngroups = 16, 8, 4, 2, 8, 2
    layer = Mamba2(d_model, d_state, d_conv, expand, headdim, ngroups)
    d_inner, nheads = expand * d_model, expand * d_model // headdim
    conv_dim = d_inner + 2 * ngroups * d_state
    shapes = {k: tuple(v.shape) for k, v in layer.state_dict().items()}
    assert shapes == {
        "in_proj.weight": (2 * d_inner + 2 * ngroups * d_state + nheads, d_model),
        "conv1d.weight": (conv_dim, 1, d_conv), "conv1d.bias": (conv_dim,),
        "dt_bias": (nheads,), "A_log": (nheads,), "D": (nheads,),
        "norm.weight": (d_inner,), "out_proj.weight": (d_model, d_inner)}
    a = -torch.exp(layer.A_log)
    assert ((a <= -1.0) & (a >= -16.0)).all()
    dt = torch.nn.functional.softplus(layer.dt_bias)
    assert ((dt >= 1e-3 - 1e-6) & (dt <= 0.1 + 1e-6)).all()


@pytest.mark.parametrize("length", [3, 4, 7, 20])  # one chunk of 4, and several
def test_output_without_the_final_state_is_the_same(length):
    layer = make(torch.float64)
    u = torch.randn(3, length, layer.d_model, dtype=torch.float64)
    y, state = layer(u)
    y_only, none = layer(u, return_state=False)
    assert none is None and state is not None
    torch.testing.assert_close(y_only, y, rtol=0, atol=1e-12)
