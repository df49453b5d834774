"""20 Hz end-effector delta control -> damped-least-squares IK -> joint position targets, in MJX.

Action (7-D, [-1, 1], the project's convention): delta EE position (x pos_scale m) and delta EE rotation as
axis-angle (x rot_scale rad), both in the robot base frame and relative to the EE pose achieved at the start
of the control step, plus the gripper command (-1 open, +1 close). The step's EE target is solved by a few
damped-least-squares IK iterations on the kinematics, with a posture term in the task's null space that pulls
the arm towards its reset pose (as robosuite's OSC does): the Panda has one joint more than the 6-D task, and
without it the redundant shoulder-elbow rotation (joints 1 and 3 turning against each other) drifts freely
during long reaches until both sit at their limits, where the IK can no longer follow the target. The arm's
position targets move from the joint angles at the start of the step to that solution along a smoothstep profile
over the first `ramp_fraction` of the physics substeps, then hold. (A step change of the targets of the stiff joint
servos jerks the hand at hundreds of m/s^2 for one substep: enough to shake a grasped object out of the fingers.)
Pure JAX: jit/vmap over environments.
"""

import dataclasses

import jax
import jax.numpy as jnp
from mujoco import mjx

from pointmap_jax.geometry import axis_angle_to_mat, mat_to_axis_angle

# RoboCasa's PandaOmron arm reset pose (rad): the env's reset and the IK's posture.
RESET_QPOS = (-0.0161, -1.0345, -0.0240, -2.2755, 0.0393, 1.5164, 0.6962)


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    control_hz: float = 20.0
    pos_scale: float = 0.05
    rot_scale: float = 0.5
    damping: float = 0.05
    ik_iterations: int = 8
    max_joint_step: float = 0.2  # rad per IK iteration (keeps far targets stable)
    ramp_fraction: float = 0.6  # of the control period over which the joint targets move to the IK solution
    posture_qpos: tuple[float, ...] = RESET_QPOS  # rad: the null-space posture term pulls towards it
    posture_gain: float = 0.05  # fraction of the posture error removed per IK iteration, in the null space; 0: off


@dataclasses.dataclass(frozen=True)
class ArmIndices:
    """Where the arm lives in a compiled model (static ints): EE site, its body, arm qpos/dof/actuator slots,
    the gripper actuator and its open/closed control values, and the base body."""

    ee_site: int
    joints: tuple[int, ...]
    qpos: tuple[int, ...]
    actuators: tuple[int, ...]
    gripper_actuator: int
    gripper_open: float
    gripper_closed: float
    base_body: int
    joint_ranges: tuple[tuple[float, float], ...]

    @classmethod
    def from_model(cls, model, prefix: str = "panda_") -> "ArmIndices":
        joints = [model.joint(f"{prefix}joint{i}") for i in range(1, 8)]
        grip = model.actuator(f"{prefix}gripper")
        lo, hi = (float(x) for x in model.actuator_ctrlrange[grip.id])
        return cls(
            ee_site=model.site(f"{prefix}ee").id,
            joints=tuple(j.id for j in joints),
            qpos=tuple(int(model.jnt_qposadr[j.id]) for j in joints),
            actuators=tuple(model.actuator(f"{prefix}act{i}").id for i in range(1, 8)),
            gripper_actuator=grip.id,
            gripper_open=hi,
            gripper_closed=lo,
            base_body=model.body(f"{prefix}link0").id,
            joint_ranges=tuple((float(a), float(b)) for a, b in (model.jnt_range[j.id] for j in joints)),
        )


def ee_pose_in_base(data: mjx.Data, arm: ArmIndices) -> tuple[jax.Array, jax.Array]:
    """EE (TCP site) position [3] and rotation [3, 3] in the robot base frame."""
    base_pos, base_rot = data.xpos[arm.base_body], data.xmat[arm.base_body].reshape(3, 3)
    pos = base_rot.T @ (data.site_xpos[arm.ee_site] - base_pos)
    rot = base_rot.T @ data.site_xmat[arm.ee_site].reshape(3, 3)
    return pos, rot


def step_target(action: jax.Array, ee_pos: jax.Array, ee_rot: jax.Array, cfg: ControllerConfig):
    """The control step's EE target (base frame) from a 7-D action and the achieved EE pose."""
    a = jnp.clip(action, -1.0, 1.0)
    target_pos = ee_pos + cfg.pos_scale * a[:3]
    target_rot = axis_angle_to_mat(cfg.rot_scale * a[3:6]) @ ee_rot
    return target_pos, target_rot


def _arm_jacobian(data: mjx.Data, arm: ArmIndices) -> jax.Array:
    """Geometric Jacobian [6, 7] of the EE site in the world frame: for revolute joint i,
    [axis_i x (p - anchor_i); axis_i] (needs only kinematics: xanchor, xaxis)."""
    joints = jnp.asarray(arm.joints)
    axis, anchor = data.xaxis[joints], data.xanchor[joints]
    p = data.site_xpos[arm.ee_site]
    return jnp.concatenate([jnp.cross(axis, p - anchor).T, axis.T], axis=0)


def solve_ik(
    model: mjx.Model, data: mjx.Data, arm: ArmIndices, target_pos, target_rot, cfg: ControllerConfig
) -> jax.Array:
    """Arm joint angles [7] reaching the base-frame EE target: `ik_iterations` damped-least-squares steps
    dq = J+ e + (I - J+ J) posture_gain (posture_qpos - q), J+ = J^T (J J^T + damping^2 I)^-1, on the kinematics
    alone, clipped to the joint limits."""
    qpos_idx = jnp.asarray(arm.qpos)
    lo, hi = (jnp.asarray(x) for x in zip(*arm.joint_ranges, strict=True))
    posture = jnp.asarray(cfg.posture_qpos, jnp.float32)
    base_rot = data.xmat[arm.base_body].reshape(3, 3)
    to_base = jnp.zeros((6, 6)).at[:3, :3].set(base_rot.T).at[3:, 3:].set(base_rot.T)

    def iteration(q, _):
        d = mjx.kinematics(model, data.replace(qpos=data.qpos.at[qpos_idx].set(q)))
        pos, rot = ee_pose_in_base(d, arm)
        err = jnp.concatenate([target_pos - pos, mat_to_axis_angle(target_rot @ rot.T)])
        jac = to_base @ _arm_jacobian(d, arm)
        pinv = jac.T @ jnp.linalg.solve(jac @ jac.T + cfg.damping**2 * jnp.eye(6), jnp.eye(6))
        dq = pinv @ err + (jnp.eye(7) - pinv @ jac) @ (cfg.posture_gain * (posture - q))
        return jnp.clip(q + jnp.clip(dq, -cfg.max_joint_step, cfg.max_joint_step), lo, hi), None

    q, _ = jax.lax.scan(iteration, data.qpos[qpos_idx], None, length=cfg.ik_iterations)
    return q


def control_step(
    model: mjx.Model, data: mjx.Data, action: jax.Array, arm: ArmIndices, cfg: ControllerConfig
) -> mjx.Data:
    """Applies one 7-D action for 1 / control_hz seconds of physics (substeps = control period / timestep): the
    arm's position targets ramp from the current joint angles to the IK solution of the step's EE target, then
    hold while physics runs."""
    substeps = max(1, round(1.0 / (cfg.control_hz * float(model.opt.timestep))))
    ramp = max(1, round(cfg.ramp_fraction * substeps))
    target_pos, target_rot = step_target(action, *ee_pose_in_base(data, arm), cfg)
    q_target = solve_ik(model, data, arm, target_pos, target_rot, cfg)
    q_start = data.qpos[jnp.asarray(arm.qpos)]
    grip = jnp.where(action[6] > 0, arm.gripper_closed, arm.gripper_open)
    actuators = jnp.asarray(arm.actuators)

    def substep(d, i):
        u = jnp.minimum((i + 1) / ramp, 1.0)
        q = q_start + u * u * (3.0 - 2.0 * u) * (q_target - q_start)
        return mjx.step(model, d.replace(ctrl=d.ctrl.at[actuators].set(q).at[arm.gripper_actuator].set(grip))), None

    data, _ = jax.lax.scan(substep, data, jnp.arange(substeps))
    return data
