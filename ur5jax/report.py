"""Figures (PNG) and report.md of a finished sweep (SPEC.md section 11).

fronts.png: every method's fronts, one panel per scene (thesis figures 6-10, 6-11).
hypervolume.png: the archive's hypervolume against the generation, one panel per scene.
profiles.png: joint angles and torques of each method's least-energy path.
arm_<scene>.png: 3-D views of the arm along those paths with the obstacles, one panel per
method, on equal axis scales.
Every legend has one entry per method (a method's seeds share its colour) and sits
beside the panels, off the curves.
"""

from __future__ import annotations

import io
from collections import Counter
from pathlib import Path

import numpy as np

from ur5jax import results
from ur5jax.scene import link_capsules
from ur5jax.thesis import THESIS_SECONDS

COLOURS = {"direct": "tab:blue", "incremental": "tab:green", "two_layer": "tab:red", "hybrid": "tab:purple"}
BESIDE = dict(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)  # a legend right of its axes


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    results.atomic_write_bytes(path, buffer.getvalue())
    _pyplot().close(fig)


def _method_legend(ax, **kwargs) -> None:
    """One legend entry per method: the lines of a method's seeds share its colour, and
    only the first carries the label."""
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles))
    ax.legend(unique.values(), unique.keys(), **kwargs)


def _label(method: str, seeds: int) -> str:
    return method if seeds == 1 else f"{method} ({seeds} seeds)"


def plot_fronts(runs, scenes, path: Path) -> None:
    """Each run's feasible front, one panel per scene, one colour (and legend entry) per
    method; the legend sits right of the panels, off the fronts."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.5 * len(scenes), 4.2), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        here = [r for r in runs if r["scene"] == scene]
        seeds = Counter(r["method"] for r in here)  # method -> its seeds on this scene
        for run in here:
            front = np.asarray(run["front"]).reshape(-1, 2)
            ax.plot(front[:, 0], front[:, 1], "o-", ms=3, lw=1, color=COLOURS.get(run["method"]),
                    label=_label(run["method"], seeds[run["method"]]), alpha=0.8)
        ax.set_xlabel("running time f1 (s)")
        ax.set_ylabel("energy f2 (J)")
        ax.set_title(f"feasible fronts: {scene}")
        ax.grid(alpha=0.3)
    _method_legend(axes[0, -1], **BESIDE)
    _save(fig, path)


def plot_hypervolume(runs, scenes, path: Path) -> None:
    """The archive's hypervolume against the generation, one panel per scene (each scene
    has its own reference point); the legend sits right of the panels, off the curves."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.5 * len(scenes), 4.2), squeeze=False)
    for ax, scene in zip(axes[0], scenes):
        here = [r for r in runs if r["scene"] == scene]
        seeds = Counter(r["method"] for r in here)  # method -> its seeds on this scene
        for run in here:
            hv = np.array([np.nan if v is None else v for v in run["history"]["hypervolume"]], float)
            ax.plot(np.arange(1, hv.size + 1), hv, color=COLOURS.get(run["method"]), lw=1.2, alpha=0.8,
                    label=_label(run["method"], seeds[run["method"]]))
        ref = ", ".join(f"{v:.3g}" for v in here[0]["reference_point"])
        ax.set_xlabel("generation")
        ax.set_ylabel("hypervolume of the archive (s J)")
        ax.set_title(f"convergence: {scene}, reference ({ref})", fontsize=10)
        ax.grid(alpha=0.3)
    _method_legend(axes[0, -1], **BESIDE)
    _save(fig, path)


def plot_profiles(paths: dict, path: Path) -> None:
    """paths: label -> npz dict; joint angles (top) and torques (bottom) against time."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, len(paths), figsize=(5 * len(paths), 6), squeeze=False, sharex="col")
    for col, (label, data) in enumerate(paths.items()):
        for j in range(data["q"].shape[1]):
            axes[0, col].plot(data["t"], data["q"][:, j], lw=1, label=f"q{j + 1}")
            axes[1, col].plot(data["t"], data["tau"][:, j], lw=1, label=f"tau{j + 1}")
        status = "feasible" if bool(data["feasible"]) else "infeasible"
        axes[0, col].set_title(f"{label}: {float(data['objectives'][0]):.2f} s, {float(data['objectives'][1]):.1f} J ({status})", fontsize=9)
        axes[0, col].set_ylabel("joint angle (rad)")
        axes[1, col].set_ylabel("joint torque (N m)")
        axes[1, col].set_xlabel("time (s)")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    axes[0, -1].legend(**BESIDE)
    axes[1, -1].legend(**BESIDE)
    _save(fig, path)


def _equal_axes(ax, points) -> None:
    """Limits around `points` (M, 3) and a box aspect equal to their ranges, so one metre
    is as long on every axis and spheres look round."""
    from matplotlib.ticker import MaxNLocator

    low, high = points.min(axis=0), points.max(axis=0)
    centre, half = (low + high) / 2, (high - low) / 2 + 0.05  # 5 cm margin
    ax.set_xlim(centre[0] - half[0], centre[0] + half[0])
    ax.set_ylim(centre[1] - half[1], centre[1] + half[1])
    ax.set_zlim(centre[2] - half[2], centre[2] + half[2])
    ax.set_box_aspect(tuple(half))
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_major_locator(MaxNLocator(4))


def plot_arm(robot, scene, paths: dict, path: Path, snapshots: int = 7) -> None:
    """3-D views, one per path: the arm's link capsules at `snapshots` instants (light =
    early), the flange trace and the obstacle spheres, on equal axis scales shared by the
    panels."""
    import jax.numpy as jnp

    from ur5jax.kinematics import forward_kinematics

    plt = _pyplot()
    n = scene.n_spheres
    centres, radii = np.asarray(scene.centres)[:n], np.asarray(scene.radii)[:n]
    u, v = np.mgrid[0 : 2 * np.pi : 24j, 0 : np.pi : 13j]
    drawn = {}
    for label, data in paths.items():
        q = jnp.asarray(data["q"], robot.body_pos.dtype)
        picks = np.linspace(0, q.shape[0] - 1, snapshots).round().astype(int)
        a, b = (np.asarray(x) for x in link_capsules(robot, q[picks]))  # (snapshots, C, 3) each
        drawn[label] = (np.asarray(forward_kinematics(robot, q))[:, :3, 3], a, b)
    extent = [np.zeros((1, 3))]  # the base
    extent += [centres - radii[:, None], centres + radii[:, None]]
    extent += [np.concatenate([flange, a.reshape(-1, 3), b.reshape(-1, 3)]) for flange, a, b in drawn.values()]
    extent = np.concatenate(extent)

    fig = plt.figure(figsize=(5.2 * len(drawn), 5.4))
    for col, (label, (flange, a, b)) in enumerate(drawn.items()):
        ax = fig.add_subplot(1, len(drawn), col + 1, projection="3d")
        for c, r in zip(centres, radii):
            ax.plot_surface(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                            c[2] + r * np.cos(v), color="0.6", alpha=0.45, linewidth=0, shade=True)
        colour = COLOURS.get(label.split(" ")[0])
        for k, shade in enumerate(np.linspace(0.2, 1.0, a.shape[0])):
            for seg_a, seg_b in zip(a[k], b[k]):
                ax.plot(*zip(seg_a, seg_b), color=colour, lw=2.2, alpha=shade)
        ax.plot(flange[:, 0], flange[:, 1], flange[:, 2], color="k", lw=1.2, ls="--", label="flange path")
        ax.scatter(*flange[0], color="k", marker="o", s=18, label="start")
        ax.scatter(*flange[-1], color="k", marker="*", s=60, label="goal")
        _equal_axes(ax, extent)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_title(label, color=colour)
        if col == 0:
            ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"{scene.name}: least-energy paths, arm at {snapshots} instants (light = early)")
    _save(fig, path)


def _load_paths(out: Path, runs, scene: str) -> dict:
    chosen = {}
    for run in runs:
        if run["scene"] != scene or run["method"] in chosen:
            continue
        file = out / "paths" / f"{run['method']}-{scene}-seed{run['seed']}.npz"
        with np.load(file) as data:
            chosen[run["method"]] = {k: data[k] for k in data.files}
    return chosen


def _thesis_seconds(method: str) -> str:
    """The thesis's MATLAB run time of `method` for report.md, "-" for a method it lacks (hybrid)."""
    return f"{THESIS_SECONDS[method]:,.0f}" if method in THESIS_SECONDS else "-"


def _update(run: dict) -> str:
    """MOEA/D's replacement variant of a run; "-" for NSGA-II and PSO, which have none."""
    return run["update"] if run["algorithm"] == "moead" else "-"


def write_all(out: Path, config, runs, prep) -> None:
    """Every figure and report.md."""
    scenes = list(prep.scenes)
    plot_fronts(runs, scenes, out / "fronts.png")
    plot_hypervolume(runs, scenes, out / "hypervolume.png")
    first = _load_paths(out, runs, scenes[0])
    plot_profiles(first, out / "profiles.png")
    for name in scenes:
        plot_arm(prep.robot, prep.scenes[name], _load_paths(out, runs, name), out / f"arm_{name}.png")

    lines = [
        f"# ur5jax sweep: preset `{config.preset}`",
        "",
        f"{len(config.methods)} methods x {len(scenes)} scenes x {len(config.seeds)} seeds; "
        f"{config.algorithm} with population {config.population}, {config.generations} generations, "
        f"N = {config.n_waypoints} waypoints, K = {config.problem.samples_per_segment} samples per segment, "
        f"initialisation `{config.initialisation}`.  The full configuration is `config.json`; "
        "`python -m ur5jax.sweep --config config.json --out NEW` reproduces it.",
        "",
        "| method | scene | seed | update | hypervolume | reference (s, J) | feasible in final population | front points | wall s | compile s | HRRT s | thesis MATLAB s (2000 x 50) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        ref = ", ".join(f"{v:.3g}" for v in r["reference_point"])
        lines.append(
            f"| {r['method']} | {r['scene']} | {r['seed']} | {_update(r)} | {r['hypervolume']:.4g} | ({ref}) | "
            f"{r['n_feasible']}/{r['population']} | {len(r['front'])} | {r['wall_s']:.1f} | {r['compile_s']:.1f} | "
            f"{r.get('planner_s', 0.0):.1f} | "
            f"{_thesis_seconds(r['method'])} |"
        )
    lines += [
        "",
        "Wall and compile times are per (method, scene) group: its seeds run as one batch; wall time "
        "includes compilation, and two_layer's HRRT planning (HRRT s) comes on top of it; hybrid's "
        "trees (HRRT s) are inside its wall time.",
        "",
    ]
    if prep.plans:
        lines.append("HRRT (two_layer waypoints): " + "; ".join(
            f"{name}: {p.message}" for name, p in prep.plans.items()))
        lines.append("")
    lines += [
        "## Fronts",
        "![fronts](fronts.png)",
        "",
        "## Convergence",
        "![hypervolume](hypervolume.png)",
        "",
        f"## Least-energy paths on {scenes[0]}",
        "![profiles](profiles.png)",
        "",
    ]
    for name in scenes:
        lines += [f"## Arm on {name}", f"![arm](arm_{name}.png)", ""]
    results.atomic_write_text(out / "report.md", "\n".join(lines))
