"""The batched quantities every MDP term reads, derived once per policy step from qpos, qvel and sensordata."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, fields

import numpy as np
import torch

from astrostab.envs.math import quat_angle_diff, quat_rotate_inverse
from astrostab.robot import RobotIndex


@dataclass
class MdpState:
    """Batch-first views and derived values; N = number of envs."""

    base_pos: torch.Tensor  # (N, 3) m, world frame
    base_quat: torch.Tensor  # (N, 4) w x y z, world frame
    base_lin_vel: torch.Tensor  # (N, 3) m/s, base frame (v^b of eq. (1))
    base_ang_vel: torch.Tensor  # (N, 3) rad/s, base frame (w^b of eq. (1))
    joint_pos: torch.Tensor  # (N, 26) rad
    joint_vel: torch.Tensor  # (N, 26) rad/s
    joint_vel_prev: torch.Tensor  # (N, 26) rad/s, one policy step earlier
    joint_torque: torch.Tensor  # (N, 26) N m, applied by the eq. (5) actuators
    actions: torch.Tensor  # (N, 26) a_t
    last_actions: torch.Tensor  # (N, 26) a_{t-1}
    last_last_actions: torch.Tensor  # (N, 26) a_{t-2}
    limb_contact: torch.Tensor  # (N, 4) 1.0 where hand/foot touches anything
    limb_force: torch.Tensor  # (N, 4) N, net contact force norm per limb
    limb_wall: torch.Tensor  # (N, 4) 1.0 where hand/foot touches the capsule
    head_contact: torch.Tensor  # (N,) bool, head touches the capsule
    torso_contact: torch.Tensor  # (N,) bool, chest or pelvis touches the capsule
    target_quat: torch.Tensor  # (N, 4)
    attitude_error: torch.Tensor  # (N,) rad, eq. (1) dtheta
    lin_speed: torch.Tensor  # (N,) m/s
    ang_speed: torch.Tensor  # (N,) rad/s
    goal_pos: torch.Tensor  # (N, 3) m, world frame: the episode's goal point (tasks with a goal; else 0)
    goal_b: torch.Tensor  # (N, 3) m, goal - base position in the base frame
    goal_dist: torch.Tensor  # (N,) m, ||goal - base position||

    def sanitize_(self, bad: torch.Tensor) -> None:
        """Zero every quantity of envs flagged `bad` (N,) so diverged worlds cannot poison rewards."""
        keep = ~bad
        for f in fields(self):
            if f.name in ("target_quat", "goal_pos"):  # per-episode givens, not derived
                continue
            t = getattr(self, f.name)
            if t.dtype == torch.bool:
                t.logical_and_(keep.view(-1, *([1] * (t.dim() - 1))))
            else:
                t.nan_to_num_(0.0, 0.0, 0.0).mul_(keep.view(-1, *([1] * (t.dim() - 1))))


Columns = slice | torch.Tensor
"""Columns of a (N, C) tensor: a basic slice where they are evenly spaced (a view), else an index tensor."""


def columns(idx, device: str = "cpu") -> Columns:
    """`idx` as a slice when it is an arithmetic progression, so that reading it is a view, not a gather.

    Advanced indexing costs ~50 us per call at (256, 60) against ~3 us for a slice; the step reads the
    sensors this way every step.
    """
    flat = [int(i) for i in np.asarray(idx).ravel()]
    step = flat[1] - flat[0] if len(flat) > 1 else 1
    if np.ndim(idx) == 1 and step > 0 and all(b - a == step for a, b in itertools.pairwise(flat)):
        return slice(flat[0], flat[-1] + 1, step)
    return torch.as_tensor(np.asarray(idx), dtype=torch.long, device=device)


def take(x: torch.Tensor, cols: Columns) -> torch.Tensor:
    """x[:, cols]: a view for a slice, one index_select (not aten::index) for an index tensor."""
    return x[:, cols] if isinstance(cols, slice) else torch.index_select(x, 1, cols)


@dataclass(frozen=True)
class SensorIndex:
    """sensordata columns, built once from a RobotIndex; evenly spaced ones as slices (read as views)."""

    torque: Columns  # 26
    limb_found: Columns  # 4
    limb_force: torch.Tensor  # the (4 limbs x 3) force columns, flattened row by row
    limb_wall: Columns  # 4
    head_wall: int
    torso_wall: Columns  # 2

    @classmethod
    def from_robot(cls, index: RobotIndex, device: str = "cpu") -> SensorIndex:
        force = torch.as_tensor(np.asarray(index.limb_force).ravel(), dtype=torch.long, device=device)
        return cls(
            columns(index.torque, device), columns(index.limb_found, device), force,
            columns(index.limb_wall, device), index.head_wall, columns(index.torso_wall, device),
        )


def derive(
    s: MdpState,
    qpos: torch.Tensor,
    qvel: torch.Tensor,
    sensordata: torch.Tensor,
    index: SensorIndex,
    ids: torch.Tensor | None = None,
    goal: bool = False,
) -> None:
    """Fill `s` in place from the simulator's arrays, for all envs or only rows `ids`; `goal`: also the goal's
    place relative to the base (tasks with a goal; the others skip its cost).

    Base kinematics come from qpos/qvel (exact at the end of the step); contacts and torques
    from the sensors of the last substep.
    """
    if ids is None:
        _derive_all(s, qpos, qvel, sensordata, index, goal)
        return
    qpos, qvel, sensordata = qpos[ids].float(), qvel[ids].float(), sensordata[ids].float()
    quat = qpos[:, 3:7]
    quat = quat / torch.linalg.vector_norm(quat, dim=-1, keepdim=True).clamp_min(1e-9)
    lin_vel = quat_rotate_inverse(quat, qvel[:, 0:3])  # free joint: world-frame linear velocity
    ang_vel = qvel[:, 3:6]  # free joint: body-frame angular velocity
    target = s.target_quat[ids]
    values = {
        "base_pos": qpos[:, 0:3],
        "base_quat": quat,
        "base_lin_vel": lin_vel,
        "base_ang_vel": ang_vel,
        "joint_pos": qpos[:, 7:],
        "joint_vel": qvel[:, 6:],
        "joint_torque": take(sensordata, index.torque),
        "limb_contact": (take(sensordata, index.limb_found) > 0).float(),
        "limb_force": torch.linalg.vector_norm(take(sensordata, index.limb_force).unflatten(1, (-1, 3)), dim=-1),
        "limb_wall": (take(sensordata, index.limb_wall) > 0).float(),
        "head_contact": sensordata[:, index.head_wall] > 0,
        "torso_contact": take(sensordata, index.torso_wall).amax(dim=-1) > 0,
        "attitude_error": quat_angle_diff(quat, target),
        "lin_speed": torch.linalg.vector_norm(lin_vel, dim=-1),
        "ang_speed": torch.linalg.vector_norm(ang_vel, dim=-1),
    }
    if goal:
        values["goal_b"] = quat_rotate_inverse(quat, s.goal_pos[ids] - values["base_pos"])
        values["goal_dist"] = torch.linalg.vector_norm(values["goal_b"], dim=-1)
    for name, value in values.items():
        getattr(s, name)[ids] = value


def _derive_all(s: MdpState, qpos: torch.Tensor, qvel: torch.Tensor, sensordata: torch.Tensor, index: SensorIndex,
                goal: bool = False):
    """`derive` for every env: the same float32 arithmetic, written straight into the state's tensors.

    The step path's version: converting only the columns it reads and writing with `out=` saves a third of
    the tensor ops, which at (N, <100) sizes cost their dispatch, not their maths.
    """
    s.base_pos.copy_(qpos[:, 0:3])
    quat = s.base_quat
    quat.copy_(qpos[:, 3:7])
    quat.div_(torch.linalg.vector_norm(quat, dim=-1, keepdim=True).clamp_min_(1e-9))
    s.base_lin_vel.copy_(quat_rotate_inverse(quat, qvel[:, 0:3].float()))  # free joint: world-frame velocity
    s.base_ang_vel.copy_(qvel[:, 3:6])  # free joint: body-frame angular velocity
    s.joint_pos.copy_(qpos[:, 7:])
    s.joint_vel.copy_(qvel[:, 6:])
    s.joint_torque.copy_(take(sensordata, index.torque))  # float64 -> float32 in the copy
    s.limb_contact.copy_(take(sensordata, index.limb_found).float() > 0)  # float32 first, as on the reset path
    force = take(sensordata, index.limb_force).float().unflatten(1, (-1, 3))
    torch.linalg.vector_norm(force, dim=-1, out=s.limb_force)
    s.limb_wall.copy_(take(sensordata, index.limb_wall).float() > 0)
    torch.gt(sensordata[:, index.head_wall].float(), 0, out=s.head_contact)
    torch.gt(take(sensordata, index.torso_wall).float().amax(dim=-1), 0, out=s.torso_contact)
    s.attitude_error.copy_(quat_angle_diff(quat, s.target_quat))
    torch.linalg.vector_norm(s.base_lin_vel, dim=-1, out=s.lin_speed)
    torch.linalg.vector_norm(s.base_ang_vel, dim=-1, out=s.ang_speed)
    if goal:
        s.goal_b.copy_(quat_rotate_inverse(quat, s.goal_pos - s.base_pos))
        torch.linalg.vector_norm(s.goal_b, dim=-1, out=s.goal_dist)


def allocate(num_envs: int, num_joints: int, target_quat: torch.Tensor, device: str) -> MdpState:
    """Preallocate an MdpState of zeros (target attitude filled in)."""

    def z(*shape, dtype=torch.float32):
        return torch.zeros(num_envs, *shape, dtype=dtype, device=device)

    return MdpState(
        base_pos=z(3),
        base_quat=z(4),
        base_lin_vel=z(3),
        base_ang_vel=z(3),
        joint_pos=z(num_joints),
        joint_vel=z(num_joints),
        joint_vel_prev=z(num_joints),
        joint_torque=z(num_joints),
        actions=z(num_joints),
        last_actions=z(num_joints),
        last_last_actions=z(num_joints),
        limb_contact=z(4),
        limb_force=z(4),
        limb_wall=z(4),
        head_contact=z(dtype=torch.bool),
        torso_contact=z(dtype=torch.bool),
        target_quat=target_quat.to(device).expand(num_envs, 4).clone(),
        attitude_error=z(),
        lin_speed=z(),
        ang_speed=z(),
        goal_pos=z(3),
        goal_b=z(3),
        goal_dist=z(),
    )
