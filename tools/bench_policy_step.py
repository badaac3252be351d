"""Benchmark: per-step latency of the exported policy graph (docs/benchmarks.md, "Policy step").

One intra-op thread, one core. The step graph exported here from --policy is timed against
each --baseline (other exported graphs, e.g. earlier exports of the same policy) in the same
run, interleaved, at batch 1 and 6, with the node count of each graph before and after
onnxruntime's own optimisation; then the like-for-like alternative to the recurrent step:
recomputing the last step's output from the episode's whole history (the parallel pass over
up to the 60-step horizon, attention and head for the last step only), as an ONNX graph and
in torch, checked to give the step graph's outputs. Prints markdown tables, p50/p99 in µs.

    python tools/bench_policy_step.py --policy models/policies/m2grpo_2p.pt --baseline OLD.onnx [--baseline …]
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
import warnings
from datetime import datetime, timezone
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


def session(path: str | Path, optimized: Path | None = None) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1
    options.log_severity_level = 3  # the "optimised model is hardware specific" note: only counted here
    if optimized is not None:
        options.optimized_model_filepath = str(optimized)
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def node_counts(path: Path, tmp: Path) -> tuple[int, int]:
    """Nodes of the graph as stored and after onnxruntime's optimisation (the graph it runs)."""
    optimized = tmp / f"{path.stem}.optimized.onnx"
    session(path, optimized)
    return len(onnx.load(str(path)).graph.node), len(onnx.load(str(optimized)).graph.node)


class RawStep:
    """session.run on a prepared feed for any step graph; each next_<state> is fed back as <state>."""

    def __init__(self, path, obs: np.ndarray):
        self.session = session(path)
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

    def __call__(self):
        for name, value in zip(self.outputs, self.session.run(self.outputs, self.feed)):
            if name.startswith("next_"):
                self.feed[name[5:]] = value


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
        slots = F.pad(feats[:, t - keep:], (0, 0, window - keep, 0))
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
              f"hidden {net.config.hidden}; load average {os.getloadavg()[0]:.1f}; "
              f"{datetime.now(timezone.utc):%Y-%m-%d %H:%M} UTC\n")
        print("| graph | nodes | after onnxruntime optimisation |\n|---|---|---|")
        for name, path in graphs.items():
            print(f"| {name} ({path.name}) | {' | '.join(map(str, node_counts(path, tmp)))} |")
        wrapper = OnnxPolicy(graph_path, threads=1)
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
