"""Loss curves of a run (train loss and accuracy per logged step, validation points) as a PNG."""

from __future__ import annotations

from pathlib import Path

from oe_data.errors import ConfigError
import oe_train.checkpoint as checkpoint
from oe_data.shards.files import atomic


def plain_ticks(axis) -> None:
    """Tick labels as plain numbers ("6", "0.5"), never "6.6×10⁰", on major and minor (log-scale) ticks."""
    from matplotlib.ticker import FuncFormatter

    plain = FuncFormatter(lambda v, _: f"{v:.3g}")
    axis.set_major_formatter(plain)
    axis.set_minor_formatter(plain)


def plot_run(run: str | Path, out: str | Path | None = None) -> Path:
    """Draw RUN/metrics.jsonl to RUN/loss.png (or `out`); returns the PNG path."""
    import matplotlib.pyplot as plt

    run = Path(run)
    fig = figure(run)
    out = Path(out) if out else run / checkpoint.PLOT
    try:
        with atomic(out) as tmp:
            fig.savefig(tmp, format="png")
    finally:
        plt.close(fig)
    return out


def figure(run: Path):
    """The figure: loss (log scale, plain ticks) and accuracy, with the best baseline's accuracy where evaluated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = checkpoint.read_metrics(run)
    train = [r for r in rows if r.get("split", "train") == "train"]
    val = [r for r in rows if r.get("split") == "validation"]
    if not train:
        raise ConfigError(f"{checkpoint.METRICS} has no training steps yet", run)
    fig, (ax_loss, ax_acc) = plt.subplots(1, 2, figsize=(10, 4), dpi=100)
    ax_loss.plot([r["step"] for r in train], [r["loss"] for r in train], label="train loss", color="tab:blue")
    if val:
        ax_loss.scatter([r["step"] for r in val], [r["loss"] for r in val], label="validation loss", color="tab:red",
                        zorder=3)
    ax_loss.set_xlabel("step")
    ax_loss.set_ylabel("cross-entropy")
    ax_loss.set_yscale("log")
    plain_ticks(ax_loss.yaxis)
    ax_loss.legend()
    ax_acc.plot([r["step"] for r in train], [r["token_acc"] for r in train], label="train token accuracy",
                color="tab:green")
    if val:
        ax_acc.scatter([r["step"] for r in val], [r["action_token_acc"] for r in val], label="validation action-token acc",
                       color="tab:red", zorder=3)
    best = [r for r in val if "best_baseline" in r]
    if best:
        ax_acc.axhline(best[-1]["best_baseline"]["action_token_acc"], color="tab:gray", linestyle="--",
                       label="best baseline action-token acc")
        verdict = "beats" if best[-1]["beats_baseline"] else "does not beat"
        ax_acc.set_title(f"validation: model {verdict} the baselines", fontsize=10)
    ax_acc.set_xlabel("step")
    ax_acc.set_ylim(0, 1)
    ax_acc.legend(loc="lower right", fontsize=8)
    fig.suptitle(run.name)
    fig.tight_layout()
    return fig
