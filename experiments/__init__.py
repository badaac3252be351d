"""The paper's experiments (Figs. 4–6, Table I): M²GRPO against its baselines, side by side (docs/experiments.md)."""
