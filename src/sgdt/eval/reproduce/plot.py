"""The few-shot figure (cross-task.png): our curves beside the paper's points."""

from __future__ import annotations

import io
from pathlib import Path

from sgdt.io import atomic_write_bytes


def plot_cross_task(study: dict, path: Path) -> None:
    """Our few-shot curves (mean and spread over fine-tuning seeds) and the paper's points,
    in the manner of the paper's figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.4), dpi=120)
    styles = {"sandwich_to_grocery": ("tab:blue", "o", "Grocery packing (from sandwich)"),
              "grocery_to_sandwich": ("tab:red", "s", "Sandwich making, 5 items (from grocery)")}
    for direction, (color, marker, label) in styles.items():
        ours = study["ours"].get(direction, {})
        xs = sorted(int(n) for n in ours)
        if xs:
            mean = [ours[str(n)]["mean"] for n in xs]
            lo = [min(ours[str(n)]["runs"]) for n in xs]
            hi = [max(ours[str(n)]["runs"]) for n in xs]
            ax.plot(xs, mean, color=color, marker=marker, label=f"ours: {label}")
            ax.fill_between(xs, lo, hi, color=color, alpha=0.15)
        paper = study["paper"][direction]
        px = sorted(int(n) for n in paper)
        ax.plot(px, [paper[str(n)] for n in px], color=color, marker=marker, linestyle="--",
                alpha=0.5, mfc="none", label=f"paper: {label}")
    ax.set_xlabel("Fine-tuning samples (episodes of the new task)")
    ax.set_ylabel("Physical success (%)\n(paper: task success rate)")
    ax.set_xlim(-2, 102)
    ax.set_ylim(0, 102)
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())
