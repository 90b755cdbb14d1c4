"""Figures (matplotlib, headless): the robot in 3-D as in the seed's Fig. 2."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def plot_robots(equilibria, path, labels=None, title="CTR equilibria"):
    """Draw each equilibrium's backbone in 3-D (mm): outer tube green, inner tube red, orifice marked."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for k, eq in enumerate(equilibria):
        inner = eq.backbone(120) * 1e3
        outer = eq.outer_backbone(80) * 1e3
        lab = labels[k] if labels else None
        ax.plot(inner[:, 0], inner[:, 1], inner[:, 2], color="tab:red", lw=1.5,
                label="inner tube" if k == 0 else None)
        ax.plot(outer[:, 0], outer[:, 1], outer[:, 2], color="tab:green", lw=3.5, alpha=0.8,
                label="outer tube" if k == 0 else None)
        ax.scatter(*inner[-1], color=plt.cm.tab10(k % 10), s=25, label=lab and f"tip, F = {lab} N")
    ax.scatter([0], [0], [0], color="tab:blue", s=60, marker="o", label="orifice")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(title)
    _equal_axes(ax, np.concatenate([eq.backbone(60) for eq in equilibria]) * 1e3)
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _equal_axes(ax, pts):
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    for set_lim, ci in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), c):
        set_lim(ci - r, ci + r)
