"""Chapter 4: the Monte Carlo workspace of the UR5 and its singular regions (figure 4-10).

    python -m experiments.workspace [--full] [--samples N] [--out DIR]

Thesis (4-12): q_i = q_i^min + (q_i^max - q_i^min) Rand, N joint states drawn uniformly
over the ranges of Table 4-3 (+-2 pi every joint), N = 60,000 as in figure 4-10 with
--full (20,000 by default; fixed seed).  Their flange positions (forward kinematics) are
projected on the xoy, yoz and xoz planes and coloured by the manipulability
w = sqrt(det(J J^T)) (Yoshikawa 1985; ur5jax.manipulability computes it as |det J|,
the same number for the UR5's square J, without the root of rounding noise).

Singular region: the thesis marks it (figure 4-10, the white areas) without a threshold.
Here a sample is singular when w < ProblemConfig.min_manipulability (0.01), the
threshold of the evaluator's optional manipulability constraint (thesis 4.4.2), so the
figure shows what that constraint would reject.  For this arm (standard DH, joints 2-4
parallel) the 6 x 6 Jacobian's determinant factors as
    det J = a2 a3 s3 s5 (a2 c2 + a3 c23 + d5 s234),
(s3 = sin q3, c23 = cos(q2 + q3), s234 = sin(q2 + q3 + q4)), so w = |det J| vanishes in
three ways: the elbow (s3 = 0, arm stretched or folded), the wrist (s5 = 0, axes 4 and 6
aligned) and the shoulder (the last factor = 0, the wrist over the axis of joint 1).
Each singular sample is labelled by the smallest of the three factors, each scaled to
[0, 1] (|s3|, |s5|, |a2 c2 + a3 c23 + d5 s234| / (|a2| + |a3| + d5)); the test suite
checks the product against ur5jax.manipulability.

Writes workspace.png, workspace.npz (q, position, manipulability), table.md, table.json.
"""

from __future__ import annotations

import sys

import jax.numpy as jnp
import numpy as np

import ur5jax
from experiments import cli
from ur5jax import thesis
from ur5jax.problem import ProblemConfig

NAME = "workspace"
SEED = 0
SIZES = (cli.Size("samples", default=20_000, full=thesis.WORKSPACE_SAMPLES, minimum=100,
                  help="Monte Carlo joint states N"),)
SINGULAR_THRESHOLD = ProblemConfig().min_manipulability
CHUNK = 10_000  # joint states per forward-kinematics call (one compiled shape)
KINDS = ("elbow", "wrist", "shoulder")
PROJECTIONS = (("xoy", 0, 1), ("yoz", 1, 2), ("xoz", 0, 2))
AXES = "xyz"


def parse_args(argv):
    return cli.parse(NAME, "Monte Carlo workspace and singular regions (thesis 4-12, figure 4-10).", SIZES, argv)


def sample_joints(robot, n: int, seed: int = SEED) -> np.ndarray:
    """(n, 6) joint states uniform in the robot's joint bounds, thesis (4-12)."""
    lower, upper = np.asarray(robot.joint_lower, float), np.asarray(robot.joint_upper, float)
    return lower + (upper - lower) * np.random.default_rng(seed).random((n, lower.size))


def flange_and_manipulability(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flange positions (n, 3) m and manipulability (n,) of joint states q (n, 6), in
    chunks of CHUNK (padded, so one shape compiles) with a progress bar."""
    n = q.shape[0]
    positions, manipulability = np.empty((n, 3)), np.empty(n)
    bar = cli.progress(n, "workspace", unit="state")
    for start in range(0, n, CHUNK):
        rows = q[start : start + CHUNK]
        block = jnp.asarray(np.pad(rows, ((0, CHUNK - rows.shape[0]), (0, 0))), robot.body_pos.dtype)
        pose = np.asarray(ur5jax.forward_kinematics(robot, block))[: rows.shape[0]]
        positions[start : start + rows.shape[0]] = pose[:, :3, 3]
        manipulability[start : start + rows.shape[0]] = np.asarray(ur5jax.manipulability(robot, block))[: rows.shape[0]]
        bar.update(rows.shape[0])
    bar.close()
    return positions, manipulability


def singular_factors(robot, q: np.ndarray) -> np.ndarray:
    """(n, 3) the scaled factors (elbow |s3|, wrist |s5|, shoulder) of det J, see the module
    docstring; their product times a2 a3 (|a2| + |a3| + d5) is w."""
    a2, a3, d5 = (float(v) for v in (robot.dh[1, 0], robot.dh[2, 0], robot.dh[4, 1]))
    q2, q3, q4, q5 = q[:, 1], q[:, 2], q[:, 3], q[:, 4]
    shoulder = a2 * np.cos(q2) + a3 * np.cos(q2 + q3) + d5 * np.sin(q2 + q3 + q4)
    return np.abs(np.stack([np.sin(q3), np.sin(q5), shoulder / (abs(a2) + abs(a3) + abs(d5))], axis=1))


def run(args) -> cli.Outputs:
    robot = ur5jax.load_robot()
    q = sample_joints(robot, args.samples)
    positions, w = flange_and_manipulability(robot, q)
    singular = w < SINGULAR_THRESHOLD
    kind = np.argmin(singular_factors(robot, q), axis=1)  # (n,) index into KINDS

    outputs = cli.Outputs(args.out)
    outputs.figure("workspace.png", plot(positions, w, singular, kind, args.samples))
    outputs.arrays("workspace.npz", q=q, position=positions, manipulability=w, singular_kind=np.where(singular, kind, -1))
    shoulder = np.array([0.0, 0.0, float(robot.dh[0, 1])])  # origin of DH frame 1 (m)
    data = table_data(positions, w, singular, kind, shoulder)
    outputs.table(table_markdown(data), data)
    return outputs


def table_data(positions, w, singular, kind, shoulder) -> dict:
    """The numbers of table.json: extents, reach, manipulability quantiles, singular shares."""
    return {
        "samples": int(positions.shape[0]),
        "seed": SEED,
        "thesis_samples": thesis.WORKSPACE_SAMPLES,
        "joint_range_rad": thesis.WORKSPACE_JOINT_RANGE,
        "singular_threshold": float(SINGULAR_THRESHOLD),
        "extent_m": {axis: [float(positions[:, i].min()), float(positions[:, i].max())] for i, axis in enumerate(AXES)},
        "min_radius_from_z_axis_m": float(np.linalg.norm(positions[:, :2], axis=1).min()),
        "max_radius_from_z_axis_m": float(np.linalg.norm(positions[:, :2], axis=1).max()),
        "max_distance_from_shoulder_m": float(np.linalg.norm(positions - shoulder, axis=1).max()),
        "manipulability_quantiles": {str(p): float(np.quantile(w, p)) for p in (0.0, 0.1, 0.5, 0.9, 1.0)},
        "singular_share": float(singular.mean()),
        "singular_share_by_kind": {k: float(np.mean(singular & (kind == i))) for i, k in enumerate(KINDS)},
    }


def table_markdown(data: dict) -> str:
    extents = [[f"{axis} (m)", lo, hi] for axis, (lo, hi) in data["extent_m"].items()]
    shares = [["all", data["singular_share"]]] + [[k, v] for k, v in data["singular_share_by_kind"].items()]
    quantiles = [[p, v] for p, v in data["manipulability_quantiles"].items()]
    return "\n\n".join([
        "# Chapter 4: Monte Carlo workspace (thesis 4-12, figure 4-10)",
        f"{data['samples']:,} joint states uniform in [-2 pi, 2 pi]^6 (Table 4-3; the thesis used "
        f"{data['thesis_samples']:,}), seed {data['seed']}.  Singular: manipulability below "
        f"{data['singular_threshold']} (ProblemConfig.min_manipulability).",
        "## Extents of the flange positions (base frame)",
        cli.markdown_table(["axis", "min", "max"], extents),
        f"Distance from the base axis {data['min_radius_from_z_axis_m']:.4f} to {data['max_radius_from_z_axis_m']:.3f} m, "
        f"from the shoulder (origin of DH frame 1) at most {data['max_distance_from_shoulder_m']:.3f} m.",
        "## Manipulability quantiles",
        cli.markdown_table(["quantile", "w"], quantiles),
        "## Share of singular samples, by the factor of det J that vanishes",
        cli.markdown_table(["kind", "share of all samples"], shares),
        "![workspace](workspace.png)",
    ])


def plot(positions, w, singular, kind, n):
    plt = cli.pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(15, 10), layout="constrained")
    order = np.argsort(w)  # high manipulability drawn last, on top
    size = max(0.5, min(4.0, 2e4 / n))
    colours = {"elbow": "tab:orange", "wrist": "tab:purple", "shoulder": "tab:red"}
    for col, (label, i, j) in enumerate(PROJECTIONS):
        top, bottom = axes[0, col], axes[1, col]
        dots = top.scatter(positions[order, i], positions[order, j], c=w[order], s=size, cmap="viridis",
                           vmin=0.0, vmax=float(w.max()), linewidths=0, rasterized=True)
        top.set_title(f"{label}: coloured by manipulability")
        bottom.scatter(positions[~singular, i], positions[~singular, j], s=size, color="0.85", linewidths=0,
                       rasterized=True, label=f"w >= {SINGULAR_THRESHOLD}")
        for k, name in enumerate(KINDS):
            pick = singular & (kind == k)
            bottom.scatter(positions[pick, i], positions[pick, j], s=size, color=colours[name], linewidths=0,
                           rasterized=True, label=f"singular, {name} ({pick.mean():.0%})")
        bottom.set_title(f"{label}: singular samples (w < {SINGULAR_THRESHOLD})")
        for ax in (top, bottom):
            ax.set_xlabel(f"{AXES[i]} (m)")
            ax.set_ylabel(f"{AXES[j]} (m)")
            ax.set_aspect("equal")
            ax.grid(alpha=0.3)
    fig.colorbar(dots, ax=axes[0, :], shrink=0.8, label="manipulability sqrt(det(J J^T))")
    fig.colorbar(dots, ax=axes[1, :], shrink=0.8).remove()  # the same width on both rows
    handles, labels = axes[1, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, markerscale=6 / size, fontsize=9)
    fig.suptitle(f"UR5 workspace, {n:,} Monte Carlo samples (thesis 4-12, figure 4-10)")
    return fig


def main(argv=None) -> int:
    return cli.main(NAME, parse_args, run, argv)


if __name__ == "__main__":
    sys.exit(main())
