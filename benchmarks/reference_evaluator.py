"""A plain NumPy + MuJoCo C path evaluator: the oracle of tests/test_problem.py and the
baseline of benchmarks/evaluator.py.

Written apart from ur5jax's JAX code on purpose: its own clamped spline (a dense solve
for the knot velocities and Hermite cubics), MuJoCo C mj_inverse for the torques and
mj_kinematics + geom_xpos/geom_xmat for the capsules, and NumPy for the sums.  It follows
SPEC.md section 6 and thesis (4-1), (4-2), (4-4)..(4-10) as ur5jax/problem.py does.
"""

from __future__ import annotations

import mujoco
import numpy as np


def clamped_spline(waypoints, intervals, k):
    """q, qd, qdd (S, D) and trapezoid weights (S,) on K points per segment + the end."""
    waypoints, h = np.asarray(waypoints, float), np.asarray(intervals, float)
    n_knots = len(waypoints)
    # C2 continuity at interior knots in terms of knot velocities v (zero at both ends):
    # v_{k-1}/h_k + 2 (1/h_k + 1/h_{k+1}) v_k + v_{k+1}/h_{k+1}
    #   = 3 ((q_k - q_{k-1}) / h_k^2 + (q_{k+1} - q_k) / h_{k+1}^2)
    a = np.zeros((n_knots, n_knots))
    rhs = np.zeros_like(waypoints)
    a[0, 0] = a[-1, -1] = 1.0
    for j in range(1, n_knots - 1):
        a[j, j - 1] = 1 / h[j - 1]
        a[j, j] = 2 / h[j - 1] + 2 / h[j]
        a[j, j + 1] = 1 / h[j]
        rhs[j] = 3 * ((waypoints[j] - waypoints[j - 1]) / h[j - 1] ** 2 + (waypoints[j + 1] - waypoints[j]) / h[j] ** 2)
    v = np.linalg.solve(a, rhs)
    qs, qds, qdds = [], [], []
    for j in range(n_knots - 1):
        for i in range(k + (1 if j == n_knots - 2 else 0)):
            s = i / k  # Hermite basis on s in [0, 1], t = s h
            p0, p1, m0, m1 = waypoints[j], waypoints[j + 1], v[j] * h[j], v[j + 1] * h[j]
            h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
            d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
            e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
            qs.append(h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1)
            qds.append((d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1) / h[j])
            qdds.append((e00 * p0 + e10 * m0 + e01 * p1 + e11 * m1) / h[j] ** 2)
    trapezoid = np.zeros(len(qs))
    for j in range(n_knots - 1):  # each sub-interval of length h_j / K gives half to either end
        for i in range(k):
            trapezoid[j * k + i] += h[j] / (2 * k)
            trapezoid[j * k + i + 1] += h[j] / (2 * k)
    return np.array(qs), np.array(qds), np.array(qdds), trapezoid


def capsules(model, data):
    """World capsule end points (C, 3) x 2 and radii (C,) after mj_kinematics."""
    ids = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    axis = data.geom_xmat[ids].reshape(-1, 3, 3)[:, :, 2] * model.geom_size[ids, 1][:, None]
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in ids]
    exempt = np.array([n.endswith("_floor_exempt") for n in names])
    return data.geom_xpos[ids] - axis, data.geom_xpos[ids] + axis, model.geom_size[ids, 0], exempt


def drive_data(model):
    out = {}
    for i in range(model.nnumeric):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_NUMERIC, i)
        adr, size = model.numeric_adr[i], model.numeric_size[i]
        out[name.removeprefix("drive_")] = model.numeric_data[adr : adr + size]
    return out


def evaluate_path(model, centres, radii, floor_height, waypoints, intervals, k=8, energy="absolute"):
    """objectives (2,) and the breakdown dict of one path (SPEC.md section 6)."""
    data = mujoco.MjData(model)
    q, qd, qdd, w = clamped_spline(waypoints, intervals, k)
    tau = np.zeros_like(q)
    pen = None
    below = None
    for s in range(len(q)):
        data.qpos[:], data.qvel[:], data.qacc[:] = q[s], qd[s], qdd[s]
        mujoco.mj_inverse(model, data)  # runs mj_kinematics too
        tau[s] = data.qfrc_inverse
        a, b, r, exempt = capsules(model, data)
        # closest points of every capsule axis to every sphere centre
        ab = b - a
        t = np.clip(np.einsum("cmk,ck->cm", centres[None] - a[:, None], ab) / np.einsum("ck,ck->c", ab, ab)[:, None], 0, 1)
        closest = a[:, None] + t[..., None] * ab[:, None]
        d = np.linalg.norm(centres[None] - closest, axis=-1) - radii[None] - r[:, None]  # (C, M)
        pen = np.maximum(0, -d) if pen is None else np.maximum(pen, np.maximum(0, -d))
        low = np.where(exempt, 0.0, np.maximum(0, floor_height - (np.minimum(a[:, 2], b[:, 2]) - r)))
        below = low if below is None else np.maximum(below, low)
    duration = float(np.sum(intervals))
    power = tau * qd
    power = np.abs(power) if energy == "absolute" else np.maximum(power, 0)
    e = float(np.sum(w * power.sum(axis=1)))
    dd = drive_data(model)
    rho = dd["gear_ratio"]
    tau_m = (dd["motor_inertia"] + dd["gear_inertia"]) * qdd * rho + tau / (rho * dd["gear_efficiency"])
    excess = lambda v, lim: float(np.sum(np.maximum(0, v / lim - 1)))
    speed = np.abs(qd).max(axis=0) * rho
    lower, upper = model.jnt_range[:, 0], model.jnt_range[:, 1]
    over = np.maximum(q - upper, lower - q).max(axis=0)
    breakdown = {
        "motor_rms_torque": excess(np.sqrt(np.sum(w[:, None] * tau_m**2, axis=0) / duration), dd["motor_rated_torque"]),
        "motor_peak_torque": excess(np.abs(tau_m).max(axis=0), dd["motor_peak_torque"]),
        "motor_speed": excess(speed, dd["motor_max_speed"]),
        "gear_mean_torque": excess(np.cbrt(np.sum(w[:, None] * np.abs(tau) ** 3, axis=0) / duration), dd["gear_rated_torque"]),
        "gear_peak_torque": excess(np.abs(tau).max(axis=0), dd["gear_peak_torque"]),
        "gear_speed": excess(speed, dd["gear_max_speed"]),
        "collision": float(pen.sum()) if pen is not None else 0.0,
        "floor": float(below.sum()),
        "joint_bounds": float(np.sum(np.maximum(0, over) / (upper - lower))),
    }
    return np.array([duration, e]), breakdown
