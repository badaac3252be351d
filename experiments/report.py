"""The figures in the paper's form (PNG) and the results tables (Markdown) from an experiment's summary."""

from __future__ import annotations

from pathlib import Path

LABELS = {"m2grpo": "M²GRPO", "happo": "HAPPO", "mappo": "MAPPO", "mhppo": "MHPPO", "masac": "MASAC"}
VARIANT_LABELS = {"full": "Full (M²GRPO + Mamba)", "no_history": "M²GRPO + Mamba no history",
                  "no_relation": "M²GRPO + Mamba no relation (mean teammates in x_t)",
                  "no_relation_strict": "M²GRPO + Mamba no relation (no teammate features)",
                  "mlp": "M²GRPO + MLP"}
PAPER = {"fig4": {"m2grpo": {"learned": 97, "random": 93}},
         "table1": {"full": 92, "no_history": 86, "no_relation": 81, "no_relation_strict": 81, "mlp": 66}}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rows(summary: list[dict], **match) -> list[dict]:
    return [r for r in summary if all(r[k] == v for k, v in match.items())]


def _bars(summary: list[dict], methods, value, error, ylabel: str, title: str, path: Path) -> None:
    """Grouped bars: one panel per evader (learned, random), one bar per method, 95 % intervals."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4), sharey=True)
    for ax, evader, tag in zip(axes, ("learned", "random"), ("(i)", "(ii)")):
        for k, method in enumerate(methods):
            rows = _rows(summary, method=method, n_pursuers=2, evader=evader, variant="full" if method == "m2grpo" else "")
            if not rows or value(rows[0]) is None:
                continue
            v, (lo, hi) = value(rows[0]), error(rows[0])
            ax.bar(k, v, color=f"C{k}", yerr=[[v - lo], [hi - v]], capsize=4)
            ax.text(k, hi, f"{v:.1f}", ha="center", va="bottom", fontsize=8)
        ax.set_xticks(range(len(methods)), [LABELS[m] for m in methods])
        ax.set_title(f"{tag} evader with a {evader} policy", fontsize=9)
    axes[0].set_ylabel(ylabel)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _rate(r):
    return 100 * r["success_rate"]


def _rate_ci(r):
    return 100 * r["ci_low"], 100 * r["ci_high"]


def _steps(r):
    return r["mean_steps"]


def _steps_ci(r):
    half = r["steps_ci"] or 0.0
    return r["mean_steps"] - half, r["mean_steps"] + half


def plot(name: str, summary: list[dict], path: Path) -> None:
    """The experiment's figure: Fig. 4 (success), Fig. 5 (steps to capture), Fig. 6 (success vs team size),
    Table I (success of each variant)."""
    from .suite import ABLATIONS, FIG4_METHODS, FIG6_METHODS

    if name == "fig4":
        _bars(summary, FIG4_METHODS, _rate, _rate_ci, "success rate (%)", "Capture success rate (2 pursuers)", path)
    elif name == "fig5":
        _bars(summary, FIG4_METHODS, _steps, _steps_ci, "mean steps to capture", "Average steps to successful capture",
              path)
    elif name == "fig6":
        plt = _pyplot()
        fig, axes = plt.subplots(1, 2, figsize=(8, 3.4), sharey=True)
        for ax, evader in zip(axes, ("learned", "random")):
            for k, method in enumerate(FIG6_METHODS):
                rows = sorted(_rows(summary, method=method, evader=evader, variant="full" if method == "m2grpo" else ""),
                              key=lambda r: r["n_pursuers"])
                if rows:
                    x = [r["n_pursuers"] for r in rows]
                    ax.errorbar(x, [_rate(r) for r in rows], yerr=[[_rate(r) - _rate_ci(r)[0] for r in rows],
                                [_rate_ci(r)[1] - _rate(r) for r in rows]], marker="o", capsize=3, color=f"C{k}",
                                label=LABELS[method])
            ax.set_xlabel("number of pursuers")
            ax.set_title(f"vs the {evader} evader", fontsize=9)
        axes[0].set_ylabel("success rate (%)")
        axes[0].legend(fontsize=8)
        fig.suptitle("Success rate for different numbers of pursuers", fontsize=10)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)
    elif name == "table1":
        plt = _pyplot()
        fig, ax = plt.subplots(figsize=(8, 3.4))
        for k, evader in enumerate(("learned", "random")):
            for j, variant in enumerate(ABLATIONS):
                rows = _rows(summary, method="m2grpo", variant=variant, n_pursuers=2, evader=evader)
                if rows:
                    v, (lo, hi) = _rate(rows[0]), _rate_ci(rows[0])
                    ax.bar(j + 0.4 * k - 0.2, v, 0.4, color=f"C{k}", yerr=[[v - lo], [hi - v]], capsize=3,
                           label=f"vs {evader}" if j == 0 else None)
        ax.set_xticks(range(len(ABLATIONS)), [v.replace("_", "\n") for v in ABLATIONS], fontsize=8)
        ax.set_ylabel("success rate (%)")
        ax.legend(fontsize=8)
        ax.set_title("Ablations, 2 pursuers vs 1 evader", fontsize=10)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)


def _pct(r) -> str:
    return f"{_rate(r):.1f} ({_rate_ci(r)[0]:.1f}–{_rate_ci(r)[1]:.1f})"


def markdown(name: str, summary: list[dict], command: str, cost: dict) -> str:
    """The experiment's tables: success with Wilson 95 % intervals (trials pooled over seeds), the seeds'
    own rates, mean steps to capture (95 % interval), training cost per seed."""
    lines = [f"### {name}", "", f"`{command}`", ""]
    if name == "table1":
        lines += ["| variant | vs learned % (95 % CI) | Δ | vs random % (95 % CI) | seeds' rates vs learned | paper % |",
                  "|---|---|---|---|---|---|"]
        full = _rows(summary, method="m2grpo", variant="full", n_pursuers=2, evader="learned")
        for variant, label in VARIANT_LABELS.items():
            learned = _rows(summary, method="m2grpo", variant=variant, n_pursuers=2, evader="learned")
            rand = _rows(summary, method="m2grpo", variant=variant, n_pursuers=2, evader="random")
            if learned:
                delta = f"{_rate(learned[0]) - _rate(full[0]):+.1f}" if full else ""
                seeds = " / ".join(f"{100 * s:.1f}" for s in learned[0]["seed_rates"])
                lines.append(f"| {label} | {_pct(learned[0])} | {delta} | {_pct(rand[0]) if rand else ''} | "
                             f"{seeds} | {PAPER['table1'][variant]} |")
    else:
        lines += ["| method | pursuers | evader | seeds | success % (95 % CI) | seeds' rates | steps to capture (95 % CI) "
                  "| train CPU s / seed | train wall s / seed | peak RSS MiB |", "|---|---|---|---|---|---|---|---|---|---|"]
        for r in summary:
            if r["variant"] not in ("", "full") or r["evader"] == "heuristic":
                continue
            steps = ("" if r["mean_steps"] is None else f"{r['mean_steps']:.1f}" if r["steps_ci"] is None
                     else f"{r['mean_steps']:.1f} ± {r['steps_ci']:.1f}")
            seeds = " / ".join(f"{100 * s:.1f}" for s in r["seed_rates"])
            lines.append(f"| {LABELS[r['method']]} | {r['n_pursuers']} | {r['evader']} | {r['seeds']} | {_pct(r)} | "
                         f"{seeds} | {steps} | {r['train_cpu_s']:.0f} | {r['train_wall_s']:.0f} | "
                         f"{r['peak_rss_mib']:.0f} |")
    lines += ["", "| method | cells | train CPU s / cell | env steps / CPU s | peak RSS MiB |", "|---|---|---|---|---|"]
    for method, c in cost["methods"].items():
        lines.append(f"| {LABELS[method]} | {c['cells']} | {c['train_cpu_s']:.0f} | {c['env_steps_per_cpu_s']:.0f} | "
                     f"{c['peak_rss_mib']:.0f} |")
    spans = ", ".join(f"{k} × {cost['cores_per_machine']} cores: {s / 3600:.2f} h" for k, s in cost["makespan_s"].items())
    lines += ["", f"All these cells: {cost['total_cpu_s'] / 3600:.2f} CPU h; makespan {spans}.", ""]
    return "\n".join(lines)
