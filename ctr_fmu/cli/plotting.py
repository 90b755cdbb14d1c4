"""Figures (matplotlib, headless): the robot in 3-D as in the seed's Fig. 2."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_perception", "plot_robots", "plot_tracking"]


def plot_robots(equilibria, path, labels=None, title="CTR equilibria"):
    """Draw each equilibrium's backbone in 3-D (mm): outer tube green, inner tube red (tubes between orange), orifice marked."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    for k, eq in enumerate(equilibria):
        inner = _draw_tubes(ax, eq, legend=k == 0)
        lab = labels[k] if labels else None
        ax.scatter(*inner[-1], color=plt.cm.tab10(k % 10), s=25, label=lab and f"tip, F = {lab} N")
    ax.scatter([0], [0], [0], color="tab:blue", s=60, marker="o", label="orifice")
    return _finish_3d(fig, ax, title, np.concatenate([eq.backbone(60) for eq in equilibria]) * 1e3, path)


def _draw_tubes(ax, eq, legend: bool) -> np.ndarray:
    """Every tube of an equilibrium along their shared backbone: the outermost green and thickest,
    the innermost red, the ones between orange; returns the innermost one (mm)."""
    n = eq.robot.n_tubes
    inner = eq.backbone(120) * 1e3
    for j in range(n - 1):
        tube = eq.tube_backbone(j, 80) * 1e3
        colour, label = ("tab:green", "outer tube") if j == 0 else ("tab:orange", f"tube {j + 1}")
        ax.plot(tube[:, 0], tube[:, 1], tube[:, 2], color=colour, lw=3.5 - 1.2 * j / max(n - 2, 1), alpha=0.8,
                label=label if legend else None)
    ax.plot(inner[:, 0], inner[:, 1], inner[:, 2], color="tab:red", lw=1.5, label="inner tube" if legend else None)
    return inner


def _finish_3d(fig, ax, title, points, path):
    """Axis labels (mm), equal axes around ``points``, legend; save to ``path`` and close."""
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title(title)
    _equal_axes(ax, points)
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


def plot_perception(job, perception, path):
    """Seed Fig. 5: left, the robot at the end of palpation, the navigation path, the radial lines
    and the perceived sphere against the true one (mm, equal axis scales); right, the palpated
    patch zoomed, in the two planes through the first contact spanned by its normal n and the
    tangents t1, t2: the estimated tips in contact, their radial lines (along the estimated
    forces), the true tips, and the true and perceived spheres' sections."""
    from ..model.environment import tangent_basis

    fig = plt.figure(figsize=(14, 6.4))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.1))
    ax = fig.add_subplot(grid[:, 0], projection="3d")
    rows = job.log.rows
    nav = np.array([r["est_tip"] for r in rows if r["stage"] == "navigation"]) * 1e3
    ax.plot(nav[:, 0], nav[:, 1], nav[:, 2], color="k", lw=2.5, label="navigation (estimated tip)")
    inner = _draw_tubes(ax, job.estimate.equilibrium, legend=True)  # the estimated shape: what the robot knows
    ax.scatter([0], [0], [0], color="red", s=60, label="insertion orifice")
    c = perception.centre * 1e3
    touch = [r for r in rows if r["stage"] == "palpation" and np.linalg.norm(r["est_force"]) > job.cfg.contact_threshold]
    for r in touch:
        p = r["est_tip"] * 1e3
        u = r["est_force"] / np.linalg.norm(r["est_force"])
        seg = np.array([p, p + np.dot(c - p, u) * u])
        ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], "k--", lw=0.4)
    spheres = ((np.array(job.cfg.sphere.centre) * 1e3, job.cfg.sphere.radius * 1e3, "0.55", "true sphere"),
               (c, perception.radius * 1e3, "tab:cyan", f"perceived ({perception.fit})"))
    uu, vv = np.meshgrid(np.linspace(0, 2 * np.pi, 30), np.linspace(0, np.pi, 15))
    for centre, radius, colour, lab in spheres:
        X = centre[0] + radius * np.cos(uu) * np.sin(vv)
        Y = centre[1] + radius * np.sin(uu) * np.sin(vv)
        Z = centre[2] + radius * np.cos(vv)
        ax.plot_wireframe(X, Y, Z, color=colour, lw=0.4, alpha=0.6, label=lab)
    ax.scatter(*c, color="tab:cyan", s=40)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    ax.set_title("Navigation, palpation and the perceived sphere (Fig. 5)", fontsize=9)
    _equal_axes(ax, np.concatenate([inner, nav, [c + perception.radius * 1e3, c - perception.radius * 1e3]]))
    ax.set_box_aspect((1, 1, 1))  # equal scales: a sphere looks like one
    ax.legend(loc="upper left", fontsize=7)

    p0 = perception.first_contact * 1e3
    n = (p0 - c) / np.linalg.norm(p0 - c)
    t1, t2 = tangent_basis(n)
    est = np.array([r["est_tip"] for r in touch]) * 1e3
    true = np.array([r["true_tip"] for r in touch]) * 1e3
    dirs = np.array([r["est_force"] / np.linalg.norm(r["est_force"]) for r in touch])
    span = max(1.5, 1.3 * np.abs(np.concatenate([(est - p0) @ t1, (est - p0) @ t2])).max())
    for k, (t, other, name) in enumerate(((t1, t2, "t1"), (t2, t1, "t2"))):
        axz = fig.add_subplot(grid[k, 1])
        for (centre, radius, colour, lab), width in zip(spheres, (3.5, 1.2)):
            d = float((centre - p0) @ other)  # the sphere's section by the plane (n, t) through p0
            rho = np.sqrt(max(radius**2 - d**2, 0.0))
            phi = np.linspace(0, 2 * np.pi, 2000)
            xs = (centre - p0) @ t + rho * np.cos(phi)
            ys = (centre - p0) @ n + rho * np.sin(phi)
            keep = (np.abs(xs) < 1.2 * span) & (ys > -span)
            axz.plot(np.where(keep, xs, np.nan), np.where(keep, ys, np.nan), color=colour, lw=width, label=lab)
        for p, u in zip(est, dirs):
            seg = np.array([p, p - 1.2 * span * u]) - p0
            axz.plot(seg @ t, seg @ n, "k--", lw=0.4)
        axz.plot((est - p0) @ t, (est - p0) @ n, "o", mfc="none", color="tab:orange", ms=5,
                 label="estimated tips in contact")
        axz.plot((true - p0) @ t, (true - p0) @ n, "x", color="tab:red", ms=3, lw=0.5, label="true tips")
        axz.set_xlim(-span, span)
        axz.set_ylim(-0.8 * span, 0.35 * span)
        axz.set_aspect("equal")
        axz.set_xlabel(f"along {name} (mm)")
        axz.set_ylabel("along n (mm)")
        axz.set_title(f"the palpated patch, plane (n, {name}) through the first contact; dashed: radial lines",
                      fontsize=8)
        if k == 0:
            axz.legend(fontsize=6, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_tracking(track, path):
    """Seed Fig. 6: the path on the perceived sphere (what the controller tracks), the same path on
    the true sphere and the actual (true) tip, per axis (mm), and the normal force over time."""
    t = track.result.time
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 8), sharex=True)
    for a, name in enumerate("xyz"):
        axes[a].plot(t, track.desired[:, a] * 1e3, "k--", lw=1.2, label="desired (perceived sphere)")
        axes[a].plot(t, track.true_desired[:, a] * 1e3, color="0.6", lw=2.5, alpha=0.6, label="desired (true sphere)")
        axes[a].plot(t, track.actual[:, a] * 1e3, color="tab:blue", lw=1.0, label="actual (true tip)")
        axes[a].set_ylabel(f"{name} (mm)")
    axes[0].legend(fontsize=7)
    est = track.result["controller.normal_force_N"]
    axes[3].plot(t, np.full_like(t, track.result["controller.desired_force_N"][-1]), "k--", lw=1.2, label="desired")
    axes[3].plot(t, track.normal_force, color="tab:red", lw=1.0, label="true")
    axes[3].plot(t, est, color="tab:orange", lw=0.8, ls=":", label="estimated")
    axes[3].set_ylabel("normal force (N)")
    axes[3].set_xlabel("time (s)")
    axes[3].legend(fontsize=7)
    r = track.rmse_position_true * 1e3
    fig.suptitle(f"Hybrid position/force control: RMSE against the true sphere's path x {r[0]:.4f}, y {r[1]:.4f}, "
                 f"z {r[2]:.4f} mm, |F| {track.rmse_force_true:.5f} N", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
