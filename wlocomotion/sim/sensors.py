"""What a :class:`~wlocomotion.sim.BatchedWorld` reports: its state as torch tensors, SI units.

Every property is computed from zero-copy views of the Newton state (``body_q``/``body_qd`` with
Newton's body-twist convention: linear velocity of the body's centre of mass in the world frame,
then angular velocity in the world frame) with a few batched torch ops, no host synchronisation.

Frames: world z up; quaternions (x, y, z, w) body-to-world; ``base_lin_vel`` is the world-frame
velocity of the base-link origin, ``base_ang_vel`` the base angular velocity in the base frame (what
a body-fixed gyro reads), ``projected_gravity`` the unit gravity direction in the base frame.
Feet are the centres of the foot spheres.
"""

from __future__ import annotations

import torch

from .kinematics import quat_rotate, quat_rotate_inv

__all__ = ["CONTACT_FORCE_THRESHOLD", "StateViews"]

CONTACT_FORCE_THRESHOLD = 1.0
"""A foot is in contact when its contact force magnitude exceeds this [N]."""


class StateViews:
    """Mixin of :class:`~wlocomotion.sim.BatchedWorld`: the documented ``(N, ...)`` state tensors.

    Expects ``_joint_q``, ``_joint_qd``, ``_body_q``, ``_body_qd`` views, the index tensors
    ``_q_idx``, ``_qd_idx``, ``_foot_body``, the base body index ``_base_body``, the local COM
    offsets ``_base_com``/``_foot_com``, the foot offset ``_foot_offset``, ``_gravity_dir`` and the
    sensor buffers ``_foot_force`` and ``_foot_friction``.
    """

    @property
    def joint_pos(self) -> torch.Tensor:
        """``(N, num_joints)`` joint angles [rad]."""
        return self._joint_q[:, self._q_idx]

    @property
    def joint_vel(self) -> torch.Tensor:
        """``(N, num_joints)`` joint velocities [rad/s]."""
        return self._joint_qd[:, self._qd_idx]

    @property
    def base_pos(self) -> torch.Tensor:
        """``(N, 3)`` base-link origin position [m], world frame."""
        return self._body_q[:, self._base_body, 0:3]

    @property
    def base_quat(self) -> torch.Tensor:
        """``(N, 4)`` base orientation (x, y, z, w), body to world."""
        return self._body_q[:, self._base_body, 3:7]

    @property
    def base_lin_vel(self) -> torch.Tensor:
        """``(N, 3)`` base-origin linear velocity [m/s], world frame."""
        qd = self._body_qd[:, self._base_body]
        lever = quat_rotate(self.base_quat, self._base_com)
        return qd[:, 0:3] - torch.linalg.cross(qd[:, 3:6], lever)

    @property
    def base_ang_vel(self) -> torch.Tensor:
        """``(N, 3)`` base angular velocity [rad/s], base frame."""
        return quat_rotate_inv(self.base_quat, self._body_qd[:, self._base_body, 3:6])

    @property
    def projected_gravity(self) -> torch.Tensor:
        """``(N, 3)`` unit gravity direction in the base frame."""
        return quat_rotate_inv(self.base_quat, self._gravity_dir)

    @property
    def foot_pos(self) -> torch.Tensor:
        """``(N, num_feet, 3)`` foot-sphere centres [m], world frame."""
        bq = self._body_q[:, self._foot_body]
        return bq[..., 0:3] + quat_rotate(bq[..., 3:7], self._foot_offset)

    @property
    def foot_vel(self) -> torch.Tensor:
        """``(N, num_feet, 3)`` foot-sphere centre velocities [m/s], world frame."""
        bq, bqd = self._body_q[:, self._foot_body], self._body_qd[:, self._foot_body]
        lever = quat_rotate(bq[..., 3:7], self._foot_offset - self._foot_com)
        return bqd[..., 0:3] + torch.linalg.cross(bqd[..., 3:6], lever)

    @property
    def foot_slip_velocity(self) -> torch.Tensor:
        """``(N, num_feet, 3)`` slip velocity of each foot [m/s], world frame: the velocity of the foot's material
        point at the contact (sphere centre − radius · ground normal), its component along the ground plane.

        Unlike the horizontal velocity of the sphere centre, this excludes rolling: a foot that rolls
        without slipping has slip velocity 0. The ground normal is that of the world's plane (z for
        heightfields). It is computed for every foot, in contact or not (see :attr:`foot_slip_speed`).
        """
        bqd = self._body_qd[:, self._foot_body]
        ez = torch.zeros_like(bqd[..., 0:3])  # built on the device: this runs inside CUDA-graph capture
        ez[..., 2] = 1.0
        normal = quat_rotate(self.ground_quat[:, None, :].expand(-1, bqd.shape[1], -1), ez)
        v = self.foot_vel - self.robot.foot_radius * torch.linalg.cross(bqd[..., 3:6], normal)
        return v - (v * normal).sum(-1, keepdim=True) * normal

    @property
    def foot_slip_speed(self) -> torch.Tensor:
        """``(N, num_feet)`` slip speed of each foot [m/s]: the norm of :attr:`foot_slip_velocity` while the foot is
        in contact (:attr:`foot_contact`), 0 in the air."""
        return torch.linalg.vector_norm(self.foot_slip_velocity, dim=-1) * self.foot_contact

    @property
    def foot_contact_force(self) -> torch.Tensor:
        """``(N, num_feet, 3)`` ground contact force on each foot [N], world frame (last substep)."""
        return self._foot_force

    @property
    def foot_friction_force(self) -> torch.Tensor:
        """``(N, num_feet, 3)`` the tangential (friction) part of :attr:`foot_contact_force` [N], world frame."""
        return self._foot_friction

    @property
    def foot_friction_use(self) -> torch.Tensor:
        """``(N, num_feet)`` friction the contact uses: |friction force| / |normal force| (0 without force).

        Coulomb friction bounds it by μ and reaches μ while the foot slides (MuJoCo's pyramidal cone bounds
        |f_t1| + |f_t2| by μ·f_n, so a foot sliding diagonally to its contact axes stays below μ). A
        proprioceptive estimate can tell two frictions apart only where the gait needs more than the lower one.
        """
        normal = torch.linalg.vector_norm(self._foot_force - self._foot_friction, dim=-1)
        tangential = torch.linalg.vector_norm(self._foot_friction, dim=-1)
        return torch.where(normal > 1e-6, tangential / normal.clamp_min(1e-6), torch.zeros_like(normal))

    @property
    def foot_contact(self) -> torch.Tensor:
        """``(N, num_feet)`` bool: the foot's contact force magnitude exceeds :data:`CONTACT_FORCE_THRESHOLD`."""
        return torch.linalg.vector_norm(self._foot_force, dim=-1) > CONTACT_FORCE_THRESHOLD
