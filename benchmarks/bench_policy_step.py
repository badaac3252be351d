"""Benchmark: per-step latency of the exported policy graph (docs/benchmarks.md, "Policy step").

One intra-op thread, one core. The step graph exported here from --policy is timed against
each --baseline (other exported graphs, e.g. earlier exports of the same policy) in the same
run, interleaved, at batch 1 and 6, with the node count of each graph before and after
onnxruntime's own optimisation, and an identity graph of the same interface (the floor of the
call); then the like-for-like alternative to the recurrent step:
recomputing the last step's output from the episode's whole history (the parallel pass over
up to the 60-step horizon, attention and head for the last step only), as an ONNX graph and
in torch, checked to give the step graph's outputs. Prints markdown tables, p50/p99 in µs.

    python benchmarks/bench_policy_step.py --policy models/policies/pursuer.pt --baseline OLD.onnx [--baseline …]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
import torch.nn.functional as F

from sharkswarm.models.export import build_card, export_network
from sharkswarm.models.onnx_policy import OnnxPolicy, OnnxPursuer
from sharkswarm.models.policy import MambaPolicy, PolicyConfig, TeamPolicy, load_policy, summary_features
from sharkswarm.sim.evaders import RandomEvader
from sharkswarm.sim.world import PoolWorld, WorldConfig


def session(path: str | Path, optimized: Path | None = None, configure=None) -> ort.InferenceSession:
    """One intra-op thread (OnnxPolicy's options); `configure(options)` changes them for a variant."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    options.log_severity_level = 3  # the "optimised model is hardware specific" note: only counted here
    if optimized is not None:
        options.optimized_model_filepath = str(optimized)
    if configure is not None:
        configure(options)
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def node_counts(path: Path, tmp: Path) -> tuple[int, int]:
    """Nodes of the graph as stored and after onnxruntime's optimisation (the graph it runs)."""
    optimized = tmp / f"{path.stem}.optimized.onnx"
    session(path, optimized)
    return len(onnx.load(str(path)).graph.node), len(onnx.load(str(optimized)).graph.node)


def identity_graph(like: Path, out: Path) -> Path:
    """A graph with `like`'s inputs and outputs that computes nothing (μ, σ sliced from the inputs,
    next_state = state): the floor of a session.run call with this interface."""
    from onnx import TensorProto, helper

    model = onnx.load(str(like))
    ends = [helper.make_tensor(name, TensorProto.INT64, [1], [v]) for name, v in (("zero", 0), ("two", 2), ("one", 1))]
    nodes = [helper.make_node("Slice", ["self_obs", "zero", "two", "one"], ["mu"]),
             helper.make_node("Slice", ["evader_obs", "zero", "two", "one"], ["sigma"]),
             helper.make_node("Identity", ["state"], ["next_state"])]
    graph = helper.make_graph(nodes, "identity", list(model.graph.input), list(model.graph.output), ends)
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(out))
    return out


class RawStep:
    """session.run on a prepared feed for any step graph; each next_<state> is fed back as <state>."""

    def __init__(self, path, obs: np.ndarray, configure=None):
        self.session = session(path, configure=configure)
        m = obs.shape[0]
        k = (obs.shape[1] - 15) // 4
        self.feed = {"self_obs": obs[:, :6], "evader_obs": obs[:, 6:15]}
        mates = np.zeros((m, 5, 4), np.float32)
        mates[:, :k] = obs[:, 15:].reshape(m, k, 4)
        mask = np.zeros((m, 5), bool)
        mask[:, :k] = True
        self.feed.update(teammates=mates, teammate_mask=mask)
        for i in self.session.get_inputs():
            if i.name not in self.feed:
                shape = [m, *i.shape[1:]]
                self.feed[i.name] = np.zeros(shape, bool if "bool" in i.type else np.float32)
        self.outputs = [o.name for o in self.session.get_outputs()]
        self.run = self.session.run

    def __call__(self):
        for name, value in zip(self.outputs, self.run(self.outputs, self.feed)):
            if name.startswith("next_"):
                self.feed[name[5:]] = value


class OrtValueStep(RawStep):
    """run_with_ort_values on OrtValues made once; next_state fed back as the OrtValue it came in."""

    def __init__(self, path, obs: np.ndarray):
        super().__init__(path, obs)
        self.feed = {name: ort.OrtValue.ortvalue_from_numpy(value) for name, value in self.feed.items()}
        self.run = self.session.run_with_ort_values


class BoundStep(RawStep):
    """IOBinding with preallocated outputs: the state swaps between two buffers, nothing allocated per call."""

    def __init__(self, path, obs: np.ndarray):
        super().__init__(path, obs)
        self.binding = self.session.io_binding()
        state = self.feed.pop("state")
        for name, value in self.feed.items():
            self.binding.bind_cpu_input(name, value)
        self.buffers = [state, np.zeros_like(state)]
        for name in ("mu", "sigma"):
            out = np.zeros((obs.shape[0], 2), np.float32)
            self.binding.bind_output(name, "cpu", 0, np.float32, out.shape, out.ctypes.data)
            setattr(self, name, out)

    def __call__(self):
        old, new = self.buffers
        self.binding.bind_input("state", "cpu", 0, np.float32, old.shape, old.ctypes.data)
        self.binding.bind_output("next_state", "cpu", 0, np.float32, new.shape, new.ctypes.data)
        self.session.run_with_iobinding(self.binding)
        self.buffers.reverse()


def call_variants(path: Path, obs: np.ndarray) -> dict:
    """The step graph's call under other call paths and session options than OnnxPolicy's."""
    def entry(key, value):
        return lambda options: options.add_session_config_entry(key, value)

    def fixed_batch(options):
        options.add_free_dimension_override_by_name("batch", obs.shape[0])

    def sequential_no_pattern(options):
        options.execution_mode, options.enable_mem_pattern = ort.ExecutionMode.ORT_SEQUENTIAL, False

    def extended(options):
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED

    configured = {"intra-op spinning off": entry("session.intra_op.allow_spinning", "0"),
                  "denormals as zero": entry("session.set_denormal_as_zero", "1"),
                  "memory pattern off": sequential_no_pattern,
                  "batch axis fixed (free-dimension override)": fixed_batch,
                  "optimisation level extended, not all": extended}
    fns = {"run_with_ort_values": OrtValueStep(path, obs), "IOBinding, preallocated outputs": BoundStep(path, obs)}
    fns.update({name: RawStep(path, obs, configure) for name, configure in configured.items()})
    return {f"step graph, {name}": fn for name, fn in fns.items()}


class LastOutput(torch.nn.Module):
    """μ, σ of an episode's last step from its whole history obs (M, T, D): the recompute alternative."""

    def __init__(self, net: MambaPolicy):
        super().__init__()
        self.net = net

    def forward(self, obs):
        net, window = self.net, self.net.config.window
        feats, _ = net.temporal(net.temporal_in(summary_features(obs)))  # (M, T, h), chunked SSD
        t = obs.shape[1]
        keep = min(t, window)
        slots = F.pad(net.fusion.keys_values(feats[:, t - keep:]), (0, 0, window - keep, 0))  # [k | v] per slot
        valid = (torch.arange(window) >= window - keep).expand(obs.shape[0], window)
        query = net._query(obs[:, -1], feats[:, -1])
        return net._head(query + net.fusion(query, slots, valid))


def percentiles(fns: dict, steps: int, rounds: int = 10) -> dict:
    """p50, p99 (µs) of each callable, `rounds` interleaved slices of steps // rounds calls each, warm-up first."""
    times = {name: [] for name in fns}
    for fn in fns.values():
        for _ in range(20):
            fn()
    for _ in range(rounds):
        for name, fn in fns.items():
            for _ in range(max(1, steps // rounds)):
                t0 = time.perf_counter_ns()
                fn()
                times[name].append(time.perf_counter_ns() - t0)
    return {name: (float(np.percentile(np.array(v) / 1e3, 50)), float(np.percentile(np.array(v) / 1e3, 99)))
            for name, v in times.items()}


def history(graph_path: Path, steps: int, batch: int) -> np.ndarray:
    """Observations (batch, steps, D) of 2-pursuer episodes driven by the graph (no capture stop)."""
    envs = max(1, batch // 2)
    world = PoolWorld(WorldConfig(n_pursuers=2, horizon=steps, capture_radius=1e-3), envs, RandomEvader())
    obs, out = world.reset(seeds=list(range(envs))), []
    pursuer = OnnxPursuer(graph_path)
    for _ in range(steps):
        out.append(obs)
        obs = world.step(pursuer.act(obs)).obs
    return np.stack(out, 2).reshape(envs * 2, steps, -1)[:batch].astype(np.float32)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", help="policy file (.pt); default: the default architecture, random weights")
    parser.add_argument("--baseline", action="append", default=[],
                        help="another step graph (.onnx) to time in the same run (repeatable)")
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--horizon", type=int, default=60, help="history length of the recompute")
    parser.add_argument("--core", type=int, help="CPU to pin to (default: the first this process may use)")
    parser.add_argument("--call-variants", action="store_true",
                        help="also time the step graph under other call paths and session options")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0] if args.core is None else args.core})
    torch.set_num_threads(1)
    team = load_policy(args.policy) if args.policy else TeamPolicy(PolicyConfig()).eval()
    net = team.nets[0]
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        graph_path = export_network(net, build_card(team, WorldConfig(observation=net.config.observation), {}, {}),
                                    tmp / "step.onnx")
        graphs = {f"baseline {i + 1}": Path(path) for i, path in enumerate(args.baseline)}
        graphs["step graph"] = graph_path
        print(f"policy step latency, {platform.machine()} {platform.processor() or ''}, one core, one intra-op "
              f"thread (CPU {sorted(os.sched_getaffinity(0))}); torch {torch.__version__}, onnxruntime {ort.__version__}; L = {net.config.window}, "
              f"hidden {net.config.hidden}\n")
        print("| graph | nodes | after onnxruntime optimisation |\n|---|---|---|")
        for name, path in graphs.items():
            print(f"| {name} ({path.name}) | {' | '.join(map(str, node_counts(path, tmp)))} |")
        wrapper = OnnxPolicy(graph_path, threads=1)
        floor_path = identity_graph(graph_path, tmp / "identity.onnx")
        recompute_path = tmp / "recompute.onnx"
        full = history(graph_path, args.horizon, 6)
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(LastOutput(net.float()), (torch.as_tensor(full[:2]),), str(recompute_path),
                              input_names=["history"], output_names=["mu", "sigma"], opset_version=17,
                              dynamic_axes={"history": {0: "batch"}, "mu": {0: "batch"}, "sigma": {0: "batch"}},
                              dynamo=False)
        recompute = session(recompute_path)
        rows = {}
        for batch in (1, 6):
            obs = full[:batch, -1]
            state = wrapper.initial_state(batch)

            def wrapped():
                nonlocal state
                _, _, state = wrapper.step(obs, state)

            fns = {f"{name}, session.run": RawStep(path, obs) for name, path in graphs.items()}
            fns["identity graph (the call floor), session.run"] = RawStep(floor_path, obs)
            if args.call_variants:
                fns.update(call_variants(graph_path, obs))
            fns["step graph, OnnxPolicy.step (checks included)"] = wrapped
            hist, hist_t = full[:batch], torch.as_tensor(full[:batch])
            fns[f"recompute from {args.horizon}-step history, onnxruntime"] = lambda: recompute.run(
                None, {"history": hist})
            fns[f"recompute from {args.horizon}-step history, torch eager"] = lambda: LastOutput(net)(hist_t)
            with torch.no_grad():
                for name, value in percentiles(fns, args.steps).items():
                    rows[(name, batch)] = value
            # Same outputs: the step graph run over the history vs the recompute of its last step.
            state = wrapper.initial_state(batch)
            for t in range(args.horizon):
                mu, sigma, state = wrapper.step(full[:batch, t], state)
            mu_r, sigma_r = recompute.run(None, {"history": hist})
            print(f"\nbatch {batch}: step graph after {args.horizon} steps vs recompute of the last step: "
                  f"max |Δμ| {np.abs(mu - mu_r).max():.1e}, max |Δσ| {np.abs(sigma - sigma_r).max():.1e}")
        print("\n| path | batch | p50 µs | p99 µs |\n|---|---|---|---|")
        for (name, batch), (p50, p99) in rows.items():
            print(f"| {name} | {batch} | {p50:.1f} | {p99:.1f} |")
        for batch in (1, 6):
            step = rows[("step graph, session.run", batch)][0]
            ratios = [f"recompute (onnxruntime) / step = "
                      f"{rows[(f'recompute from {args.horizon}-step history, onnxruntime', batch)][0] / step:.1f}×"]
            ratios[:0] = [f"{name} / step = {rows[(f'{name}, session.run', batch)][0] / step:.2f}×"
                          for name in graphs if name != "step graph"]
            print(f"batch {batch} (p50): " + ", ".join(ratios))


if __name__ == "__main__":
    main()
