"""Pictures: the comparison figure, learning curves, and episode pictures (PNG, GIF, PLY).

Everything renders headless (matplotlib's Agg backend).
"""

from __future__ import annotations

import csv
import glob
import os

import numpy as np

from search_coverage_envs.contract import CLASSES, FLOOR, FRONTIER, OBSTACLE, TARGET, TRAIL, WALL, ObsLayout

# Colours by the contract's class id.
_COLOURS = {WALL: "#5a78c8", FLOOR: "#7cc47c", TARGET: "#ff9600", OBSTACLE: "#a0702c", TRAIL: "#b040b0",
            FRONTIER: "#d03030"}
_CLASS_COLOURS = {c: (CLASSES[c], colour) for c, colour in _COLOURS.items()}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_comparison(summary: dict, path: str, title: str | None = None) -> None:
    """Mean |T|+|F| per step for each agent, its 95 % CI band, and dashed best/worst lines."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    for i, (name, s) in enumerate(summary["agents"].items()):
        colour = f"C{i}"
        steps = np.arange(len(s["mean"]))
        ax.plot(steps, s["mean"], color=colour, label=f"{name} ({s['final_points']['mean']:.1f})")
        ax.fill_between(steps, s["ci95_low"], s["ci95_high"], color=colour, alpha=0.2, linewidth=0)
        ax.plot(steps, s["best"]["points"], color=colour, linestyle="--", linewidth=0.8)
        ax.plot(steps, s["worst"]["points"], color=colour, linestyle="--", linewidth=0.8)
    ax.set_xlabel("step")
    ax.set_ylabel("|T| + |F| (target + floor voxels)")
    meta = summary.get("meta", {})
    ax.set_title(title or f"{meta.get('env', '')}: {s['episodes']} episodes; dashed: best / worst")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def ema(values: np.ndarray, alpha: float) -> np.ndarray:
    """The paper's smoothing: x_{t+1} = alpha * x_t + (1 - alpha) * R_t, from x_0 = R_0."""
    out = np.empty(len(values), dtype=np.float64)
    x = float(values[0]) if len(values) else 0.0
    for i, r in enumerate(values):
        x = alpha * x + (1 - alpha) * float(r)
        out[i] = x
    return out


def read_monitor(logdir: str) -> np.ndarray:
    """Episode returns from every SB3 ``*monitor.csv`` under ``logdir``, in time order."""
    files = sorted(glob.glob(os.path.join(logdir, "**", "*monitor.csv"), recursive=True))
    if not files:
        raise ValueError(f"no *monitor.csv under {logdir!r}")
    rows = []
    for fn in files:
        with open(fn) as f:
            f.readline()  # the JSON header line
            for row in csv.DictReader(f):
                rows.append((float(row["t"]), float(row["r"])))
    rows.sort()
    return np.array([r for _, r in rows])


def plot_training(logdirs: list[str], path: str, alphas=(0.99, 0.997)) -> None:
    """Episode return smoothed with the paper's EMA, one line per run and per alpha."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    for i, d in enumerate(logdirs):
        r = read_monitor(d)
        ax.plot(r, color=f"C{i}", alpha=0.15, linewidth=0.6)
        for a, style in zip(alphas, ("-", ":")):
            ax.plot(ema(r, a), color=f"C{i}", linestyle=style, label=f"{os.path.basename(os.path.normpath(d))} EMA {a}")
    ax.set_xlabel("episode")
    ax.set_ylabel("return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _world_points(obs: np.ndarray, grid_shape, layout: ObsLayout | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World xyz (n, 3) and class ids (n,) of an observation's points (the contract's): ``layout``,
    else the one its channel count names."""
    return (layout or ObsLayout.from_shape(obs.shape)).world_points(obs, grid_shape)


def plot_episode(frames: list[dict], path: str, snapshots: list[int] | None = None) -> None:
    """The paper's trajectory figure: the cloud by class, the path so far, at chosen steps.

    :param frames: one dict per step with ``obs``, ``pose`` and ``grid_shape``
    """
    plt = _plt()
    snapshots = snapshots or sorted({0, len(frames) // 3, 2 * len(frames) // 3, len(frames) - 1})
    n = len(snapshots)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 3.4), dpi=110, squeeze=False)
    nx, ny = frames[0]["grid_shape"]
    path_xy = np.array([(f["pose"][0] + 0.5, f["pose"][1] + 0.5) for f in frames])
    for ax, k in zip(axes[0], snapshots):
        xyz, cls = _world_points(frames[k]["obs"], frames[k]["grid_shape"], frames[k].get("layout"))
        for c, (name, colour) in _CLASS_COLOURS.items():
            sel = cls == c
            if sel.any():
                ax.scatter(xyz[sel, 0], xyz[sel, 1], s=4 if c != TARGET else 2, c=colour, label=name)
        ax.plot(path_xy[: k + 1, 0], path_xy[: k + 1, 1], color="#1e3cdc", linewidth=1)
        x, y, h = frames[k]["pose"]
        ax.annotate("", xy=(x + 0.5 + 0.6 * np.cos(h * np.pi / 2), y + 0.5 + 0.6 * np.sin(h * np.pi / 2)),
                    xytext=(x + 0.5, y + 0.5), arrowprops={"arrowstyle": "->", "color": "#1e3cdc"})
        ax.set_xlim(0, nx)
        ax.set_ylim(0, ny)
        ax.set_aspect("equal")
        ax.set_title(f"step {k}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0][0].legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def plot_head_to_head(episodes: dict[str, list[dict]], path: str, title: str = "") -> None:
    """Agents on the same layout: each one's final cloud and path (top-down), and the points
    over steps of all of them.

    :param episodes: label -> frames (``obs``, ``pose``, ``grid_shape``, ``points``), as
        :func:`sb3_pointcloud.evaluation.record_episode` gives them
    """
    plt = _plt()
    n = len(episodes)
    fig, axes = plt.subplots(1, n + 1, figsize=(3.3 * n + 4.2, 3.5), dpi=110,
                             gridspec_kw={"width_ratios": [1] * n + [1.35]})
    colours = ["#1e3cdc", "#d2691e", "#2e8b57", "#8b008b"]
    for k, (ax, (label, frames)) in enumerate(zip(axes[:n], episodes.items())):
        nx, ny = frames[0]["grid_shape"]
        xyz, cls = _world_points(frames[-1]["obs"], frames[-1]["grid_shape"], frames[-1].get("layout"))
        for c, (name, colour) in _CLASS_COLOURS.items():
            sel = cls == c
            if sel.any():
                ax.scatter(xyz[sel, 0], xyz[sel, 1], s=4 if c != TARGET else 2, c=colour, label=name)
        path_xy = np.array([(f["pose"][0] + 0.5, f["pose"][1] + 0.5) for f in frames])
        ax.plot(path_xy[:, 0], path_xy[:, 1], color=colours[k % len(colours)], linewidth=1.2)
        ax.plot(*path_xy[0], "o", color=colours[k % len(colours)], markersize=4)
        ax.set_xlim(0, nx)
        ax.set_ylim(0, ny)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{label}: {frames[-1]['points']} points", fontsize=9)
    axes[0].legend(fontsize=6, loc="upper left")
    curve = axes[n]
    for k, (label, frames) in enumerate(episodes.items()):
        curve.plot([f["points"] for f in frames], color=colours[k % len(colours)], label=label)
    curve.set_xlabel("step")
    curve.set_ylabel("target + floor points")
    curve.legend(fontsize=8)
    curve.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def write_ply(obs: np.ndarray, grid_shape, path: str, layout: ObsLayout | None = None) -> int:
    """The cloud of an observation as an ASCII PLY (x y z, and colour by class); returns n.
    ``layout``: the observation's (else the one its channel count names)."""
    xyz, cls = _world_points(obs, grid_shape, layout)
    rgb = {c: tuple(int(col[i : i + 2], 16) for i in (1, 3, 5)) for c, (_, col) in _CLASS_COLOURS.items()}
    with open(path, "w") as f:
        f.write("ply\nformat ascii 1.0\n")
        f.write(f"element vertex {len(xyz)}\nproperty float x\nproperty float y\nproperty float z\n")
        f.write("property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
        for p, c in zip(xyz, cls):
            r, g, b = rgb[int(c)]
            f.write(f"{p[0]:.5f} {p[1]:.5f} {p[2]:.5f} {r} {g} {b}\n")
    return len(xyz)


def write_gif(images: list[np.ndarray], path: str, fps: int = 4) -> None:
    """An animated GIF of ``rgb_array`` renders."""
    from PIL import Image

    frames = [Image.fromarray(np.asarray(im, dtype=np.uint8)) for im in images]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
