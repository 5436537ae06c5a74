"""Loss curves as CSV and as a figure like the paper's Fig. 7."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from fusionnav.atomic import atomic_path

CURVE_COLUMNS = ["epoch", "train_loss", "val_loss", "lr"]


def write_loss_curve_csv(history: list[dict], path: Path) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=CURVE_COLUMNS)
        writer.writeheader()
        writer.writerows(history)


def read_loss_curve_csv(path: Path) -> list[dict]:
    with open(path, newline="") as handle:
        return [{k: (int(v) if k == "epoch" else float(v)) for k, v in row.items()} for row in csv.DictReader(handle)]


def plot_loss_curve(
    history: list[dict], path: Path, title: str, best_epoch: int | None = None, loss_name: str = "MSE loss (rad/s)$^2$"
) -> None:
    """Training and validation loss per epoch (log scale), learning-rate drops marked."""
    epochs = [r["epoch"] for r in history]
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.plot(epochs, [r["train_loss"] for r in history], "o-", label="training loss", ms=3)
    ax.plot(epochs, [r["val_loss"] for r in history], "s-", label="validation loss", ms=3)
    for prev, row in zip(history, history[1:]):
        if row["lr"] < prev["lr"]:
            ax.axvline(row["epoch"], color="grey", ls=":", lw=1)
            ax.text(row["epoch"], ax.get_ylim()[1], f" lr {row['lr']:.1e}", fontsize=7, va="top", color="grey")
    if best_epoch is not None:
        ax.axvline(best_epoch, color="green", ls="--", lw=1, label=f"best epoch ({best_epoch})")
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel(loss_name)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
