"""Figures in the style of the paper: Fig. 5 (regulation) and Fig. 10 (tracking).

matplotlib is the optional `plot` extra; `require_matplotlib` says so clearly when absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .engine import SimResult

LABELS = {"sdre": "SDRE", "integral_sdre": "Integral SDRE", "servo_sdre": "Servo-SDRE",
          "pid": "PID"}


class PlotUnavailableError(RuntimeError):
    pass


def require_matplotlib():  # returns matplotlib.pyplot, headless
    """pyplot on the file-writing Agg backend; PlotUnavailableError when the `plot` extra is
    missing. The one place the project loads matplotlib for figures."""
    try:
        import matplotlib
    except ImportError:
        raise PlotUnavailableError("plots need matplotlib: pip install 'bimppi-link[plot]'") \
            from None
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_regulation(runs: dict[str, SimResult], path: str | Path, title: str = "") -> Path:
    """Fig. 5: (a) phi, (b) phi_dot, (c) tau for each controller."""
    plt = require_matplotlib()
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 8.0), sharex=True)
    for name, run in runs.items():
        label = LABELS.get(name, name)
        axes[0].plot(run.t, run.phi, label=label)
        axes[1].plot(run.t, run.phi_dot, label=label)
        axes[2].plot(run.t, run.torque, label=label, linewidth=0.8)
    axes[0].axhline(0.0, color="k", linewidth=0.5)
    axes[0].set_ylabel(r"$\phi$ (rad)")
    axes[1].set_ylabel(r"$\dot\phi$ (rad/s)")
    axes[2].set_ylabel(r"$\tau_\phi$ (N m)")
    axes[2].set_xlabel("time (s)")
    for tag, ax in zip("abc", axes, strict=True):
        ax.grid(True, alpha=0.3)
        ax.set_title(f"({tag})", loc="left", fontsize=9)
    axes[0].legend(loc="upper right")
    fig.suptitle(title or "Regulation from x(0) = [0.3, 0] with disturbance")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_tracking(runs: dict[str, SimResult], path: str | Path, title: str = "",
                  zoom_deg: float = 5.0) -> Path:
    """Fig. 10: reference vs angle (deg), tracking error (deg) in full and zoomed to the
    runs that stay within `zoom_deg`, and the roll torque."""
    plt = require_matplotlib()
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 10.0), sharex=True,
                             gridspec_kw={"height_ratios": [2, 1.2, 1.2, 1]})
    first = next(iter(runs.values()))
    axes[0].plot(first.t, np.degrees(first.phi_ref), "k--", label="reference", linewidth=1.2)
    close = []
    for name, run in runs.items():
        label = LABELS.get(name, name)
        err = np.degrees(run.error)
        axes[0].plot(run.t, np.degrees(run.phi), label=label, linewidth=1.0)
        axes[1].plot(run.t, err, label=label, linewidth=0.9)
        line, = axes[2].plot(run.t, err, label=label, linewidth=0.9)
        if np.max(np.abs(err)) <= zoom_deg:
            close.append(np.max(np.abs(err)))
        else:
            line.set_visible(False)
        axes[3].plot(run.t, run.torque, label=label, linewidth=0.6)
    if close:
        lim = 1.15 * max(close)
        axes[2].set_ylim(-lim, lim)
    axes[0].set_ylabel(r"$\phi$ (deg)")
    axes[1].set_ylabel(r"$e_\phi$ (deg)")
    axes[2].set_ylabel(r"$e_\phi$ zoom (deg)")
    axes[2].set_title(f"runs within {zoom_deg:g} deg only", loc="right", fontsize=8)
    for ax in axes[1:3]:
        ax.axhline(0.0, color="k", linewidth=0.5)
    axes[3].set_ylabel(r"$\tau_\phi$ (N m)")
    axes[3].set_xlabel("time from the start of the turn (s)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper left")
    fig.suptitle(title or "Full-perimeter tracking, reference a t")
    fig.tight_layout()
    return save_figure(fig, path)


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Write `fig` (creating the folder) and free it."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return p
