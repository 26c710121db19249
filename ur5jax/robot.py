"""The robot model: an MJCF file read once into arrays that the JAX code uses.

Everything the kinematics, dynamics and collision code needs is taken from the MjModel
(SPEC.md section 2): the serial chain (body_pos, body_quat, jnt_axis, inertials,
armature, damping), the link capsules (geoms), the joint bounds (jnt_range, used as
optimiser bounds only) and the drive-train data (the MJCF `<custom>` block).  Where the
chain has the standard-DH form the DH table is recovered too, for the analytic inverse
kinematics of thesis (2-4)..(2-20).
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

DEFAULT_MJCF = Path(__file__).resolve().parent.parent / "assets" / "ur5.xml"

_DRIVE_FIELDS = (
    "gear_ratio",
    "gear_efficiency",
    "gear_inertia",
    "gear_rated_torque",
    "gear_peak_torque",
    "gear_max_speed",
    "motor_inertia",
    "motor_rated_torque",
    "motor_peak_torque",
    "motor_max_speed",
)


class RobotError(ValueError):
    """The MJCF does not load or does not describe a 6-joint serial hinge chain."""


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class Robot:
    """Arrays of one serial arm with `dof` hinge joints (here 6), all in SI units.

    Chain (body i carries joint i, i = 0..dof-1, parent = body i-1, body -1 = world):
      body_pos (dof, 3), body_rot (dof, 3, 3): pose of body i in its parent at q = 0.
      joint_axis (dof, 3): hinge axis in body i.
      mass (dof,), com (dof, 3): COM in body i, inertia (dof, 3, 3) about the COM in body i.
      armature (dof,), damping (dof,).
      flange_pos (3,), flange_rot (3, 3): tool flange in the last body (site "flange").
    Collision capsules (C of them): capsule_body (C,) int body index (-1 = world),
      capsule_a, capsule_b (C, 3) end points in that body, capsule_radius (C,),
      capsule_floor_exempt (C,) bool.
    joint_lower, joint_upper (dof,): optimiser bounds (rad).
    gravity (3,).  drive: dict of (dof,) drive-train arrays (SPEC.md section 6).
    dh: (dof, 3) rows (a, d, alpha) when the chain is standard DH, else None.
    Static (not traced): mj_model, path, capsule_names.
    """

    body_pos: jax.Array
    body_rot: jax.Array
    joint_axis: jax.Array
    mass: jax.Array
    com: jax.Array
    inertia: jax.Array
    armature: jax.Array
    damping: jax.Array
    flange_pos: jax.Array
    flange_rot: jax.Array
    capsule_a: jax.Array
    capsule_b: jax.Array
    capsule_radius: jax.Array
    capsule_floor_exempt: jax.Array
    joint_lower: jax.Array
    joint_upper: jax.Array
    gravity: jax.Array
    drive: dict
    dh: jax.Array | None
    capsule_body: tuple = ()
    mj_model: mujoco.MjModel | None = None
    path: str = ""
    capsule_names: tuple = ()

    _STATIC = ("capsule_body", "mj_model", "path", "capsule_names")

    @property
    def dof(self) -> int:
        return self.body_pos.shape[0]

    def tree_flatten(self):
        fields = [f.name for f in dataclasses.fields(self)]
        dynamic = [n for n in fields if n not in self._STATIC]
        return (
            tuple(getattr(self, n) for n in dynamic),
            (tuple(dynamic), tuple((n, getattr(self, n)) for n in self._STATIC)),
        )

    @classmethod
    def tree_unflatten(cls, aux, children):
        dynamic, static = aux
        return cls(**dict(zip(dynamic, children)), **dict(static))

    def __hash__(self):  # the static part is what identifies a robot inside jit
        return hash((self.path, id(self.mj_model)))


def _quat_to_rot(quat: np.ndarray) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=np.float64))
    return out.reshape(3, 3)


def _dh_table(body_pos, body_rot, joint_axis, flange_pos, flange_rot) -> np.ndarray | None:
    """Recover (a_i, d_i, alpha_i) from child offsets pos = (a, 0, d), rot = Rx(alpha).

    Returns None when the chain is not of that form (then no analytic IK)."""
    dof = body_pos.shape[0]
    offsets = [(body_pos[i + 1], body_rot[i + 1]) for i in range(dof - 1)]
    offsets.append((flange_pos, flange_rot))
    rows = []
    for i, (p, r) in enumerate(offsets):
        alpha = np.arctan2(r[2, 1], r[1, 1])
        c, s = np.cos(alpha), np.sin(alpha)
        rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        if (
            abs(p[1]) > 1e-9
            or not np.allclose(r, rx, atol=1e-9)
            or not np.allclose(joint_axis[i], [0, 0, 1], atol=1e-12)
        ):
            return None
        rows.append((p[0], p[2], alpha))
    if not (np.allclose(body_pos[0], 0, atol=1e-12) and np.allclose(body_rot[0], np.eye(3), atol=1e-12)):
        return None
    return np.array(rows)


_MODELS: dict[str, mujoco.MjModel] = {}


def _digest(model: mujoco.MjModel) -> str:
    buffer = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buffer)
    return hashlib.sha256(buffer.tobytes()).hexdigest()


def _canonical(model: mujoco.MjModel) -> mujoco.MjModel:
    """The first MjModel this process loaded with the same content as `model` (its MJB
    bytes, `mj_saveModel`), else `model`.

    A Robot's static part holds its MjModel, which compares by identity, so without this
    every `load_robot` gave a new pytree structure and every jitted function taking the
    robot traced and lowered again: a second sweep in one process (the tests run dozens)
    repeated seconds of tracing per group.  Robots of equal models now share the object;
    ur5jax only reads it (the MJX backend).  A kept model that a caller has changed since
    no longer matches its content and is not handed out again (the new one replaces it).
    """
    key = _digest(model)
    kept = _MODELS.get(key)
    if kept is not None and _digest(kept) == key:
        return kept
    _MODELS[key] = model
    return model


def load_robot(path: str | Path | None = None, *, dtype=None) -> Robot:
    """Load the robot of `assets/ur5.xml` (or another MJCF path) into a `Robot`.

    Raises RobotError with one line naming the problem when the file does not load or is
    not a serial chain of hinge joints with a "flange" site.
    """
    path = Path(path) if path is not None else DEFAULT_MJCF
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except Exception as err:  # mujoco raises ValueError with a multi-line message
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise RobotError(f"cannot load MJCF {path}: {first}") from None
    model = _canonical(model)

    dof = model.njnt
    if dof == 0 or model.nq != dof or model.nv != dof:
        raise RobotError(f"{path}: expected only hinge joints, got nq={model.nq}, nv={model.nv}")
    if np.any(model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
        raise RobotError(f"{path}: every joint must be a hinge")
    bodies = model.jnt_bodyid
    if not np.array_equal(bodies, np.arange(1, dof + 1)) or not np.array_equal(
        model.body_parentid[1 : dof + 1], np.arange(0, dof)
    ):
        raise RobotError(f"{path}: bodies 1..{dof} must form one serial chain, one joint each")
    if model.nbody != dof + 1:
        raise RobotError(f"{path}: expected {dof + 1} bodies (world + one per joint), got {model.nbody}")
    if np.any(np.abs(model.jnt_pos) > 0):
        raise RobotError(f"{path}: joint anchors must sit at their body origins")
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "flange")
    if site < 0 or model.site_bodyid[site] != dof:
        raise RobotError(f"{path}: needs a site named 'flange' on the last body")

    body_pos = model.body_pos[1:].copy()
    body_rot = np.stack([_quat_to_rot(q) for q in model.body_quat[1:]])
    joint_axis = model.jnt_axis.copy()
    inertia = []
    for b in range(1, dof + 1):
        r = _quat_to_rot(model.body_iquat[b])
        inertia.append(r @ np.diag(model.body_inertia[b]) @ r.T)
    flange_pos = model.site_pos[site].copy()
    flange_rot = _quat_to_rot(model.site_quat[site])

    capsules = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
    cap_a, cap_b, names = [], [], []
    for g in capsules:
        axis = _quat_to_rot(model.geom_quat[g])[:, 2] * model.geom_size[g, 1]
        cap_a.append(model.geom_pos[g] - axis)
        cap_b.append(model.geom_pos[g] + axis)
        names.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}")

    drive = {}
    for field in _DRIVE_FIELDS:
        nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "drive_" + field)
        if nid < 0:
            raise RobotError(f"{path}: missing <numeric name='drive_{field}'> in <custom>")
        adr, size = model.numeric_adr[nid], model.numeric_size[nid]
        if size != dof:
            raise RobotError(f"{path}: drive_{field} has {size} entries, expected {dof}")
        drive[field] = model.numeric_data[adr : adr + size].copy()

    dh = _dh_table(body_pos, body_rot, joint_axis, flange_pos, flange_rot)
    lower, upper = model.jnt_range[:, 0].copy(), model.jnt_range[:, 1].copy()
    if np.any(lower >= upper):
        raise RobotError(f"{path}: every joint needs a range lower < upper (used as optimiser bounds)")

    conv = (lambda a: jnp.asarray(a, dtype=dtype)) if dtype is not None else jnp.asarray
    return Robot(
        body_pos=conv(body_pos),
        body_rot=conv(body_rot),
        joint_axis=conv(joint_axis),
        mass=conv(model.body_mass[1:].copy()),
        com=conv(model.body_ipos[1:].copy()),
        inertia=conv(np.stack(inertia)),
        armature=conv(model.dof_armature.copy()),
        damping=conv(model.dof_damping.copy()),
        flange_pos=conv(flange_pos),
        flange_rot=conv(flange_rot),
        capsule_a=conv(np.array(cap_a).reshape(-1, 3)),
        capsule_b=conv(np.array(cap_b).reshape(-1, 3)),
        capsule_radius=conv(model.geom_size[capsules, 0].copy()),
        capsule_floor_exempt=jnp.asarray([n.endswith("_floor_exempt") for n in names], dtype=bool),
        joint_lower=conv(lower),
        joint_upper=conv(upper),
        gravity=conv(model.opt.gravity.copy()),
        drive={k: conv(v) for k, v in drive.items()},
        dh=None if dh is None else conv(dh),
        capsule_body=tuple(int(model.geom_bodyid[g]) - 1 for g in capsules),
        mj_model=model,
        path=str(path),
        capsule_names=tuple(names),
    )
