"""Figures of a plan: the predicted σ against the campaign size, and the planned poses in 3-D."""
from pathlib import Path

import numpy as np

from gcal.planning.plan import Plan
from gcal.planning.random_campaigns import sigma_curves
from gcal.report.style import plain


def draw_sigma_curves(ax, curves: dict, plan: Plan):
    """Largest predicted σ against the number of configurations, plan and random (log scale)."""
    to_um = 1e6
    ax.fill_between(curves["n"], curves["random_low"] * to_um, curves["random_high"] * to_um, color="0.85",
                    label="random, 10–90 %")
    ax.plot(curves["n"], curves["random_median"] * to_um, "o-", color="0.4", label="random, median of 20")
    ax.plot(curves["n"], curves["plan"] * to_um, "s-", color="C0", label=f"plan ({plan.criterion})")
    if plan.equivalent_random is not None:
        ax.axhline(plan.largest[1] * to_um, color="C0", lw=0.8, ls=":")
        ax.annotate(f"{len(plan.rows)} planned ≈ {plan.equivalent_random} random",
                    (len(plan.rows), plan.largest[1] * to_um), textcoords="offset points", xytext=(8, 8))
    ax.set_yscale("log")
    ax.set_xlabel("configurations")
    ax.set_ylabel("largest predicted σ (µm or µrad)")
    ax.set_title(f"{plan.method}, {plain(plan.robot.name)}")
    ax.legend()
    return ax


def draw_planned_poses(ax, plan: Plan, pool_t: np.ndarray | None = None):
    """The planned platform origins in F_-1 (3-D axes) over the base joints, coloured by visiting order (colour bar)."""
    base = plan.robot.base
    ring = np.vstack([base, base[:1]])
    ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], "k-", lw=1, label="base joints")
    if pool_t is not None:
        shown = pool_t[::max(1, len(pool_t) // 2000)]             # at most about 2000 dots
        ax.scatter(shown[:, 0], shown[:, 1], shown[:, 2], s=1, color="0.75", label="candidates")
    t = plan.world_t_ee
    ax.plot(t[:, 0], t[:, 1], t[:, 2], "-", color="C0", lw=0.8)
    points = ax.scatter(t[:, 0], t[:, 1], t[:, 2], c=np.arange(1, len(t) + 1), cmap="viridis", s=18,
                        label="planned")
    ax.set_xlabel("x (m, base frame)")
    ax.set_ylabel("y (m, base frame)")
    ax.set_zlabel("z (m, base frame)")
    ax.set_title(f"{len(t)} planned configurations ({plan.criterion}), colour = visiting order")
    ax.legend(loc="upper left")
    from matplotlib.ticker import MaxNLocator
    bar = ax.figure.colorbar(points, ax=ax, shrink=0.6, pad=0.12, label="visiting order (1 = measured first)")
    bar.ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    return points


def write_plots(directory: Path, plan: Plan) -> list[Path]:
    """``sigma_vs_configurations.png`` and ``planned_poses.png`` in ``directory``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    directory.mkdir(parents=True, exist_ok=True)
    curves = sigma_curves(plan)
    written = []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    draw_sigma_curves(ax, curves, plan)
    fig.tight_layout()
    written.append(directory / "sigma_vs_configurations.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    draw_planned_poses(ax, plan, plan.curves.get("pool_t"))
    fig.tight_layout()
    written.append(directory / "planned_poses.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    return written
