"""``BatchedWorld``: N replicated Newton worlds stepped by MuJoCo-Warp, exposed as torch tensors.

One Newton model holds ``num_worlds`` copies of *robot + its own ground*; ``SolverMuJoCo`` (the
mujoco_warp backend) steps them all at once on Warp's CPU backend or on CUDA. One control step
(``substeps`` physics steps, the contact sensor, and the non-finite guard) is recorded once as a Warp
graph and replayed with ``wp.capture_launch`` — on CPU as on CUDA — so a step costs no Python loop
and no host synchronisation.

State tensors, their frames and units are documented in :mod:`wlocomotion.sim.sensors`.
"""

from __future__ import annotations

import math

import newton
import torch
import warp as wp
from newton.sensors import SensorContact

from ..robots import RobotSpec
from ..utils.capture import gc_paused
from .contact import ContactModel, contact_model, default_contact
from .kinematics import quat_mul, quat_rotate
from .sensors import CONTACT_FORCE_THRESHOLD, StateViews
from .terrain import Terrain

__all__ = ["BatchedWorld", "CONTACT_FORCE_THRESHOLD", "RESET_STATE"]

RESET_STATE = ("joint_pos", "joint_vel", "base_pos", "base_quat", "base_vel")
"""The explicit initial values :meth:`BatchedWorld.reset` accepts (keywords, one row per world)."""


@wp.kernel
def _guard_kernel(
    joint_q: wp.array2d[float],
    joint_qd: wp.array2d[float],
    bad: wp.array[bool],
):
    """Flag worlds whose joint state holds NaN/Inf (OR-ed into ``bad``, which may already hold flags)."""
    w = wp.tid()
    nonfinite = int(0)  # noqa: UP018 -- Warp: a dynamic int variable, mutated in the loop below
    for i in range(joint_q.shape[1]):
        if not wp.isfinite(joint_q[w, i]):
            nonfinite = 1
    for i in range(joint_qd.shape[1]):
        if not wp.isfinite(joint_qd[w, i]):
            nonfinite = 1
    if nonfinite == 1:
        bad[w] = True


@wp.kernel
def _zero_flagged_forces(force: wp.array2d[wp.vec3], friction: wp.array2d[wp.vec3], bad: wp.array[bool]):
    w, f = wp.tid()
    if bad[w]:
        force[w, f] = wp.vec3(0.0, 0.0, 0.0)
        friction[w, f] = wp.vec3(0.0, 0.0, 0.0)


def _check_device(device) -> torch.device:
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device must be 'cpu' or 'cuda[:N]', got {device!r}") from None
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'cpu' or 'cuda[:N]', got {device!r}")
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device {device!r} requested but CUDA is not available")
        dev = torch.device("cuda", dev.index if dev.index is not None else torch.cuda.current_device())
    return dev


class BatchedWorld(StateViews):
    """N replicated worlds of one robot on one terrain.

    Args:
        robot: The robot (see :func:`wlocomotion.robots.load_robot`).
        num_worlds: Number of worlds N (≥ 1).
        device: ``"cpu"`` or ``"cuda[:N]"``.
        terrain: A :class:`Terrain`; flat ground when ``None``.
        sim_dt: Physics step [s].
        substeps: Physics steps per :meth:`step` call (control period = ``sim_dt * substeps``).
        seed: Seed of the reset randomisation.
        contact: The MuJoCo-Warp solver and foot–ground contact settings: a
            :class:`~wlocomotion.sim.contact.ContactModel`, a preset name of
            :data:`~wlocomotion.sim.contact.CONTACT_PRESETS` or a dict of its fields;
            :func:`~wlocomotion.sim.contact.default_contact` when ``None``.

    Raises:
        ValueError: On a non-positive ``num_worlds``/``substeps``/``sim_dt``, an unknown device, or a
            terrain that is not a :class:`Terrain`.
    """

    def __init__(
        self,
        robot: RobotSpec,
        num_worlds: int,
        *,
        device: str = "cpu",
        terrain: Terrain | None = None,
        sim_dt: float = 0.005,
        substeps: int = 2,
        seed: int = 0,
        contact: str | ContactModel | dict | None = None,
    ):
        if not isinstance(robot, RobotSpec):
            raise ValueError(
                f"robot must be a RobotSpec (use wlocomotion.robots.load_robot), got {type(robot).__name__}"
            )
        if not isinstance(num_worlds, int) or isinstance(num_worlds, bool) or num_worlds <= 0:
            raise ValueError(f"num_worlds must be a positive int, got {num_worlds!r}")
        if not isinstance(substeps, int) or substeps <= 0:
            raise ValueError(f"substeps must be a positive int, got {substeps!r}")
        if not (isinstance(sim_dt, (int, float)) and math.isfinite(sim_dt) and 0 < sim_dt <= 0.05):
            raise ValueError(f"sim_dt must be in (0, 0.05] s, got {sim_dt!r}")
        terrain = Terrain.flat() if terrain is None else terrain
        if not isinstance(terrain, Terrain):
            raise ValueError(f"terrain must be a wlocomotion.sim.Terrain, got {terrain!r}")
        self.robot, self.num_worlds, self.terrain = robot, num_worlds, terrain
        self.device = _check_device(device)
        self.contact = default_contact() if contact is None else contact_model(contact)
        """The :class:`~wlocomotion.sim.contact.ContactModel` this world runs."""
        self.sim_dt, self.substeps = float(sim_dt), substeps
        self.control_dt = self.sim_dt * substeps
        wp.init()
        self._wp_device = wp.device_from_torch(self.device)
        # Warp must run on torch's stream, or torch ops on the zero-copy views would race the solver.
        self._wp_stream = (
            wp.stream_from_torch(torch.cuda.current_stream(self.device)) if self.device.type == "cuda" else None
        )
        self._generator = torch.Generator(device=self.device).manual_seed(seed)
        self._friction_graph = None  # notify_friction runs eagerly until _capture records it
        self._build()
        self._capture()

    # ------------------------------------------------------------------ construction
    def _build(self) -> None:
        r, n, dev = self.robot, self.num_worlds, self.device
        template = newton.ModelBuilder()
        newton.solvers.SolverMuJoCo.register_custom_attributes(template)
        template.add_mjcf(str(r.mjcf_path), floating=True, enable_self_collisions=False)
        if self.terrain.is_heightfield:
            h = self.terrain.heights
            hf = newton.Heightfield(
                data=h,
                nrow=h.shape[0],
                ncol=h.shape[1],
                hx=self.terrain.size / 2,
                hy=self.terrain.size / 2,
                min_z=0.0,
                max_z=max(float(h.max()), 1e-3),
            )
            template.add_shape_heightfield(heightfield=hf, label="ground")
        else:
            template.add_shape_plane(width=0.0, length=0.0, label="ground")
        builder = newton.ModelBuilder()
        builder.replicate(template, n)
        with wp.ScopedDevice(self._wp_device):
            self.model = model = builder.finalize(device=self._wp_device)

        self._coords = model.joint_coord_count // n
        self._dofs = model.joint_dof_count // n
        self._bodies = model.body_count // n
        labels0 = [lbl.split("/")[-1] for lbl in model.joint_label[: model.joint_count // n]]
        qstart = model.joint_q_start.numpy()
        dstart = model.joint_qd_start.numpy()
        missing = [j for j in r.joint_names if j not in labels0]
        if missing:
            raise ValueError(f"robot {r.name}: joints {missing} not found in the Newton model")
        self._q_idx = torch.tensor([int(qstart[labels0.index(j)]) for j in r.joint_names], device=dev)
        self._passive_idx = torch.tensor(
            [int(qstart[labels0.index(j)]) for j in r.passive_joint_names], dtype=torch.long, device=dev
        )
        self._passive_pos = torch.tensor(r.standing_passive_pos, device=dev)
        self._qd_idx = torch.tensor([int(dstart[labels0.index(j)]) for j in r.joint_names], device=dev)
        body0 = [lbl.split("/")[-1] for lbl in model.body_label[: self._bodies]]
        self._base_body = body0.index(r.base_body)
        self._foot_body = torch.tensor([body0.index(b) for b in r.foot_bodies], device=dev)
        shape_names = [lbl.split("/")[-1] for lbl in model.shape_label]
        shape_world = model.shape_world.numpy()
        foot_shapes = [[-1] * r.num_feet for _ in range(n)]
        ground = [-1] * n
        for s, (name, w) in enumerate(zip(shape_names, shape_world)):
            if name in r.foot_geoms:
                foot_shapes[w][r.foot_geoms.index(name)] = s
            elif name == "ground":
                ground[w] = s
        self._foot_shapes = torch.tensor(foot_shapes, device=dev)
        self._ground_shapes = torch.tensor(ground, device=dev)

        # per-world slope: orient every world's ground plane, and start the robot upright on it
        self.slope_angle, self.slope_heading = (t.to(dev) for t in self.terrain.per_world(n))
        self.ground_quat = self.terrain.ground_quat_xyzw(n).to(dev)
        shape_tf = wp.to_torch(model.shape_transform)
        if self.terrain.kind == "slope":
            shape_tf[self._ground_shapes, 3:7] = self.ground_quat
        com = wp.to_torch(model.body_com).view(n, self._bodies, 3)
        self._base_com = com[:, self._base_body].clone()
        self._foot_com = com[:, self._foot_body].clone()
        self._foot_offset = torch.tensor(r.foot_offset, device=dev).expand(n, r.num_feet, 3)

        # initial (default) state: the standing equilibrium, on the slope's normal
        self.init_joint_pos = torch.tensor(r.standing_joint_pos, device=dev).expand(n, -1).clone()
        standing_quat = torch.tensor(r.standing_base_quat, device=dev).expand(n, 4)
        self.init_base_quat = quat_mul(self.ground_quat, standing_quat)
        up = torch.tensor([0.0, 0.0, r.nominal_base_height], device=dev).expand(n, 3)
        self.init_base_pos = quat_rotate(self.ground_quat, up)
        self.default_joint_pos = torch.tensor(r.default_joint_pos, device=dev)
        model_q = wp.to_torch(model.joint_q).view(n, self._coords)
        model_q[:, 0:3] = self.init_base_pos
        model_q[:, 3:7] = self.init_base_quat
        model_q[:, self._q_idx] = self.init_joint_pos
        model_q[:, self._passive_idx] = self._passive_pos
        self._joint_lower = torch.tensor(r.joint_lower, device=dev)
        self._joint_upper = torch.tensor(r.joint_upper, device=dev)

        with self._scope():
            self.solver = self.contact.make_solver(model, self._foot_shapes.flatten().tolist() + ground)
            self.state_0, self.state_1 = model.state(), model.state()
            self.control = model.control()
            newton.eval_fk(model, model.joint_q, model.joint_qd, self.state_0)
            self.state_1.assign(self.state_0)
            self.contact_sensor = SensorContact(
                model, sensing_shapes=self._foot_shapes.flatten().tolist(), request_contact_attributes=False
            )
            self.contacts = newton.CollisionPipeline(
                model, rigid_contact_max=self.solver.get_max_contact_count(), soft_contact_max=0
            ).contacts()
            self.observables = self.solver.observables(
                kinds=self.contact_sensor.solver_observable_kinds, contacts=self.contacts
            )
            self._bad = wp.zeros(n + 1, dtype=bool)  # last entry: Newton's global world, never set
            self._reset_mask = wp.zeros(n + 1, dtype=bool)
        self.friction = torch.ones(n, device=dev)
        """``(N,)`` current foot/ground friction coefficient of each world."""
        self.set_friction(self.friction.clone())
        self.added_base_mass = torch.zeros(n, device=dev)
        """``(N,)`` mass added to each world's base body [kg] (:meth:`set_added_base_mass`)."""
        self.motor_strength = torch.ones(n, device=dev)
        """``(N,)`` scale of each world's servo gains and torque limits (:meth:`set_motor_strength`)."""
        self._nominal_base_mass = float(model.body_mass.numpy()[self._base_body])
        self._nominal_base_inertia = (
            wp.to_torch(model.body_inertia).view(n, self._bodies, 3, 3)[:, self._base_body].clone()
        )
        self._nominal_forcerange = wp.to_torch(self.solver.mjw_model.actuator_forcerange).clone()  # (N, actuators, 2)
        self._gravity_dir = torch.tensor([0.0, 0.0, -1.0], device=dev).expand(n, 3)
        self._hfield = None if not self.terrain.is_heightfield else torch.as_tensor(self.terrain.heights, device=dev)

        # zero-copy torch views (the captured graph always leaves its results in state_0)
        self._joint_q = wp.to_torch(self.state_0.joint_q).view(n, self._coords)
        self._joint_qd = wp.to_torch(self.state_0.joint_qd).view(n, self._dofs)
        self._body_q = wp.to_torch(self.state_0.body_q).view(n, self._bodies, 7)
        self._body_qd = wp.to_torch(self.state_0.body_qd).view(n, self._bodies, 6)
        self._target_q = wp.to_torch(self.control.joint_target_q).view(n, self._coords)
        self._target_q[:, self._q_idx] = self.default_joint_pos
        self._foot_force = wp.to_torch(self.contact_sensor.total_force).view(n, r.num_feet, 3)
        self._foot_friction = wp.to_torch(self.contact_sensor.total_force_friction).view(n, r.num_feet, 3)
        self._bad_t = wp.to_torch(self._bad)[:n]
        self._reset_mask_t = wp.to_torch(self._reset_mask)[:n]
        self.nonfinite = torch.zeros(n, dtype=torch.bool, device=dev)
        """``(N,)`` bool: worlds that held NaN/Inf (state or action) in the last step and were reset."""

    def _simulate(self) -> None:
        n = self.num_worlds
        for _ in range(self.substeps):
            self.state_0.clear_forces()
            self.solver.step(
                self.state_0, self.state_1, self.control, self.contacts, self.sim_dt, observables=self.observables
            )
            self.state_0, self.state_1 = self.state_1, self.state_0
        if self.substeps % 2:
            self.state_1.assign(self.state_0)  # hand the result back to the original buffers
            self.state_0, self.state_1 = self.state_1, self.state_0
        self.contact_sensor.update(self.state_0, self.contacts, observables=self.observables)
        jq = self.state_0.joint_q.reshape((n, self._coords))
        jqd = self.state_0.joint_qd.reshape((n, self._dofs))
        wp.launch(_guard_kernel, dim=n, inputs=[jq, jqd, self._bad])
        self.solver.reset(
            self.state_0, world_mask=self._bad, flags=newton.StateFlags.JOINT_Q | newton.StateFlags.JOINT_QD
        )
        newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._bad[:n])
        feet = (n, self.robot.num_feet)
        sensor = self.contact_sensor
        wp.launch(
            _zero_flagged_forces,
            dim=feet,
            inputs=[sensor.total_force.reshape(feet), sensor.total_force_friction.reshape(feet), self._bad],
        )

    def _reset_kernels(self) -> None:
        n = self.num_worlds
        self.solver.reset(self.state_0, world_mask=self._reset_mask, flags=newton.StateFlags.NONE)
        newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._reset_mask[:n])

    def _scope(self):
        return wp.ScopedStream(self._wp_stream) if self._wp_stream is not None else wp.ScopedDevice(self._wp_device)

    def _capture(self) -> None:
        with self._scope():
            saved = self.model.state()
            saved.assign(self.state_0)
            self._simulate()  # warm-up: compiles kernels and allocates lazy solver buffers
            self._reset_kernels()
            self._notify_shape_properties()
            self.state_0.assign(saved)
            self.state_1.assign(saved)
        # CUDA cannot capture on torch's legacy default stream: record on a private stream, replay
        # on torch's stream (a graph may be launched on any stream of its device).
        if self._wp_stream is not None:
            wp.synchronize_device(self._wp_device)
            scope = wp.ScopedStream(wp.Stream(self._wp_device))
        else:
            scope = wp.ScopedDevice(self._wp_device)
        # CUDA: the garbage goes before the capture (a finalized old graph breaks it); the CPU skips the
        # collection (about half a world build's time) and only keeps the collector off during the capture
        with scope, gc_paused(collect=self._wp_stream is not None):
            with wp.ScopedCapture() as cap:
                self._simulate()
            self._step_graph = cap.graph
            with wp.ScopedCapture() as cap:
                self._reset_kernels()
            self._reset_graph = cap.graph
            with wp.ScopedCapture() as cap:
                self._notify_shape_properties()
            self._friction_graph = cap.graph
        self._bad_t.zero_()
        self._foot_force.zero_()
        self._foot_friction.zero_()

    def seed(self, seed: int) -> None:
        """Reseed the reset randomisation."""
        self._generator.manual_seed(int(seed))

    # ------------------------------------------------------------------ stepping
    def step(self, joint_targets: torch.Tensor) -> None:
        """Advance every world by one control step (``substeps`` physics steps).

        Args:
            joint_targets: ``(N, num_joints)`` joint position targets [rad] in ``robot.joint_names``
                order, on this world's device. Targets are clamped to the joint limits. A row with a
                NaN/Inf entry holds the default pose and its world is flagged in :attr:`nonfinite`
                and reset, as is any world whose state turns non-finite.

        Raises:
            ValueError: On a wrong shape, dtype or device.
        """
        self.check_targets(joint_targets)
        self.write_targets(joint_targets)
        self.simulate()
        self.read_flags()

    def check_targets(self, joint_targets: torch.Tensor) -> None:
        """Raise ``ValueError`` unless ``joint_targets`` is a ``(N, num_joints)`` tensor on this device."""
        shape = (self.num_worlds, self.robot.num_joints)
        if not isinstance(joint_targets, torch.Tensor) or tuple(joint_targets.shape) != shape:
            got = (
                tuple(joint_targets.shape) if isinstance(joint_targets, torch.Tensor) else type(joint_targets).__name__
            )
            raise ValueError(f"joint_targets must be a tensor of shape {shape}, got {got}")
        if joint_targets.device != self.device:
            raise ValueError(f"joint_targets is on {joint_targets.device}, the world is on {self.device}")

    # The three parts of step(), for callers that capture their own torch ops around the physics
    # (TorchRL envs replay write_targets + their action processing, and read_flags + their
    # observation/reward code, as CUDA graphs).
    def write_targets(self, joint_targets: torch.Tensor) -> None:
        """Sanitise, clamp and store the targets of the next :meth:`simulate` (torch ops only, no sync)."""
        finite = torch.isfinite(joint_targets).all(dim=1)
        safe = torch.where(finite[:, None], joint_targets.to(torch.float32), self.default_joint_pos)
        self._target_q[:, self._q_idx] = torch.clamp(safe, self._joint_lower, self._joint_upper)
        self._bad_t.copy_(~finite)

    def simulate(self) -> None:
        """Replay the captured control step (physics substeps, contact sensor, non-finite guard)."""
        wp.capture_launch(self._step_graph, stream=self._wp_stream)

    def read_flags(self) -> None:
        """Publish the non-finite flags of the last :meth:`simulate` into :attr:`nonfinite`."""
        self.nonfinite.copy_(self._bad_t)

    def reset(
        self, mask: torch.Tensor | None = None, *, joint_pos_noise: float = 0.0, yaw_range: float = 0.0, **state
    ) -> None:
        """Send the worlds selected by ``mask`` back to their initial state; the others stay bit-identical.

        The initial state is the robot's standing equilibrium on its world's terrain, optionally
        randomised (uniform joint offsets of ±``joint_pos_noise`` rad, yaw in ±``yaw_range`` rad), or
        the explicit values given. Explicit tensors have one row per world; only masked rows are used.

        Args:
            mask: ``(N,)`` bool; ``None`` resets every world.
            joint_pos_noise: Half-width of the uniform joint-angle randomisation [rad].
            yaw_range: Half-width of the uniform base-yaw randomisation [rad].
            **state: Explicit initial values (:data:`RESET_STATE`), passed to :meth:`write_reset_state`:
                ``joint_pos`` ``(N, num_joints)`` joint angles [rad]; ``joint_vel`` ``(N, num_joints)`` joint
                velocities [rad/s] (default zero); ``base_pos`` ``(N, 3)`` base position [m] in the world
                frame; ``base_quat`` ``(N, 4)`` base orientation (x, y, z, w); ``base_vel`` ``(N, 6)`` base
                free-joint velocity (linear [m/s], angular [rad/s]) (default zero).
        """
        n, dev = self.num_worlds, self.device
        if mask is None:
            mask = torch.ones(n, dtype=torch.bool, device=dev)
        if not isinstance(mask, torch.Tensor) or tuple(mask.shape) != (n,) or mask.dtype != torch.bool:
            raise ValueError(f"mask must be a bool tensor of shape ({n},), got {getattr(mask, 'shape', mask)!r}")
        if mask.device != dev:
            raise ValueError(f"mask is on {mask.device}, the world is on {dev}")
        unknown = sorted(set(state) - set(RESET_STATE))
        if unknown:
            raise TypeError(f"reset() got unknown state {unknown}; the explicit state is one of {RESET_STATE}")
        u_joint, u_yaw = self.reset_uniforms(joint_pos_noise, yaw_range)
        self.write_reset_state(
            mask, joint_pos_noise=joint_pos_noise, u_joint=u_joint, yaw_range=yaw_range, u_yaw=u_yaw, **state
        )
        self.launch_reset()

    def reset_uniforms(
        self, joint_pos_noise: float = 0.0, yaw_range: float = 0.0, *, out: tuple | None = None
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """The U(0, 1) numbers :meth:`reset` draws from the world's generator for its randomisation: ``(N,
        num_joints)`` for the joint offsets and ``(N,)`` for the yaw, each None where its range is 0.

        ``out``: a pair of tensors of those shapes to draw into (static buffers of a recorded reset).
        """
        joint, yaw = (None, None) if out is None else out
        kw = {"generator": self._generator, "device": self.device}
        n = self.num_worlds
        u_joint = torch.rand(self.init_joint_pos.shape, out=joint, **kw) if joint_pos_noise else None
        u_yaw = torch.rand((n,), out=yaw, **kw) if yaw_range else None
        return u_joint, u_yaw

    def write_reset_state(
        self,
        mask: torch.Tensor,
        *,
        joint_pos: torch.Tensor | None = None,
        joint_vel: torch.Tensor | None = None,
        base_pos: torch.Tensor | None = None,
        base_quat: torch.Tensor | None = None,
        base_vel: torch.Tensor | None = None,
        joint_pos_noise: float = 0.0,
        u_joint: torch.Tensor | None = None,
        yaw_range: float = 0.0,
        u_yaw: torch.Tensor | None = None,
    ) -> None:
        """The torch half of :meth:`reset`: write the initial state of the ``mask`` rows, randomised with the
        pre-drawn ``u_joint``/``u_yaw`` (:meth:`reset_uniforms`). Torch ops only, no host read, no random
        draw: it can be recorded in a CUDA graph. :meth:`launch_reset` then runs the solver's reset."""
        n, dev = self.num_worlds, self.device
        q = torch.zeros(n, self._coords, device=dev)
        qd = torch.zeros(n, self._dofs, device=dev)
        jp = self.init_joint_pos if joint_pos is None else joint_pos
        if joint_pos_noise:
            jp = jp + (u_joint * 2 - 1) * joint_pos_noise
        q[:, self._q_idx] = torch.clamp(jp, self._joint_lower, self._joint_upper)
        q[:, self._passive_idx] = self._passive_pos  # closed-loop legs start closed (standing pose)
        quat = self.init_base_quat if base_quat is None else base_quat
        if yaw_range:
            yaw = (u_yaw * 2 - 1) * yaw_range
            zq = torch.stack([torch.zeros_like(yaw), torch.zeros_like(yaw), torch.sin(yaw / 2), torch.cos(yaw / 2)], -1)
            quat = quat_mul(self.ground_quat, quat_mul(zq, quat_mul(_quat_conj(self.ground_quat), quat)))
        q[:, 0:3] = self.init_base_pos if base_pos is None else base_pos
        q[:, 3:7] = quat
        if joint_vel is not None:
            qd[:, self._qd_idx] = joint_vel
        if base_vel is not None:
            qd[:, 0:6] = base_vel
        m = mask[:, None]
        self._joint_q.copy_(torch.where(m, q, self._joint_q))
        self._joint_qd.copy_(torch.where(m, qd, self._joint_qd))
        self._foot_force.masked_fill_(mask[:, None, None], 0.0)
        self._foot_friction.masked_fill_(mask[:, None, None], 0.0)
        self._reset_mask_t.copy_(mask)

    def launch_reset(self) -> None:
        """The Warp half of :meth:`reset`: replay the captured masked solver reset and forward kinematics."""
        wp.capture_launch(self._reset_graph, stream=self._wp_stream)

    def set_friction(self, mu: torch.Tensor) -> None:
        """Set each world's foot and ground friction coefficient (sliding, MuJoCo ``friction[0]``).

        Both the feet and the world's own ground get ``mu`` (MuJoCo uses the max of the two geoms).

        Args:
            mu: ``(N,)`` friction coefficients, finite and ≥ 0.

        Raises:
            ValueError: On a wrong shape or a negative/non-finite entry.
        """
        mu = torch.as_tensor(mu, dtype=torch.float32, device=self.device)
        if tuple(mu.shape) != (self.num_worlds,):
            raise ValueError(f"mu must have shape ({self.num_worlds},), got {tuple(mu.shape)}")
        if not bool(torch.isfinite(mu).all() and (mu >= 0).all()):
            raise ValueError(f"mu must be finite and >= 0, got {mu.tolist()}")
        self.write_friction(mu)
        self.notify_friction()

    def write_friction(self, mu: torch.Tensor) -> None:
        """The torch half of :meth:`set_friction` (unchecked ``(N,)`` values; recordable in a CUDA graph);
        :meth:`notify_friction` then hands the new values to the solver."""
        if getattr(self, "_mu_table", None) is None:  # made once, outside any recorded graph (the first call)
            self._mu_table = wp.to_torch(self.model.shape_material_mu)
        table = self._mu_table
        table[self._foot_shapes] = mu[:, None]
        table[self._ground_shapes] = mu
        self.friction.copy_(mu)

    def notify_friction(self) -> None:
        """The solver half of :meth:`set_friction`: refresh its contact properties from the material table
        (a captured graph of ``SolverMuJoCo.notify_model_changed(SHAPE_PROPERTIES)``: one launch instead of the
        eager call's Python and kernel launches, which a reset that draws friction would pay on every step)."""
        if self._friction_graph is None:  # during construction, before the graphs are captured
            with self._scope():
                self._notify_shape_properties()
        else:
            wp.capture_launch(self._friction_graph, stream=self._wp_stream)

    def _notify_shape_properties(self) -> None:
        # Newton skips its host-side mesh-scale check while capturing: the worlds never resize a mesh
        self.solver.notify_model_changed(newton.ModelFlags.SHAPE_PROPERTIES)

    def set_added_base_mass(self, mass: torch.Tensor) -> None:
        """Add ``mass`` [kg] to each world's base body (a payload; negative removes mass).

        The base's inertia is scaled with its mass (the payload spread like the body's own mass); its
        centre of mass stays. Changing the mass refreshes the solver's model constants (about 17 ms on
        a CPU for a few worlds), so call it at construction or between episodes, not every step.

        Args:
            mass: ``(N,)`` added mass [kg]; the base mass must stay > 0.

        Raises:
            ValueError: On a wrong shape, a non-finite entry or a base mass that would not stay positive.
        """
        mass = self._per_world(mass, "mass")
        if not bool((mass > -self._nominal_base_mass).all()):
            raise ValueError(
                f"mass must stay above -{self._nominal_base_mass} kg (the base's own), got {mass.tolist()}"
            )
        n, b = self.num_worlds, self._base_body
        ratio = (self._nominal_base_mass + mass) / self._nominal_base_mass
        wp.to_torch(self.model.body_mass).view(n, self._bodies)[:, b] = self._nominal_base_mass * ratio
        wp.to_torch(self.model.body_inv_mass).view(n, self._bodies)[:, b] = 1.0 / (self._nominal_base_mass * ratio)
        inertia = self._nominal_base_inertia * ratio[:, None, None]
        wp.to_torch(self.model.body_inertia).view(n, self._bodies, 3, 3)[:, b] = inertia
        wp.to_torch(self.model.body_inv_inertia).view(n, self._bodies, 3, 3)[:, b] = torch.linalg.inv(inertia)
        self.added_base_mass.copy_(mass)
        with self._scope():
            self.solver.notify_model_changed(newton.ModelFlags.BODY_INERTIAL_PROPERTIES)

    def set_motor_strength(self, scale: torch.Tensor) -> None:
        """Scale each world's servos: PD gains Kp, Kd and torque limit, all by ``scale`` (1 = the robot's constants).

        Refreshes the solver's actuator and joint constants; call it at construction or between
        episodes, not every step.

        Args:
            scale: ``(N,)`` factors, finite and > 0.

        Raises:
            ValueError: On a wrong shape or an entry that is not finite and positive.
        """
        scale = self._per_world(scale, "scale")
        if not bool((scale > 0).all()):
            raise ValueError(f"scale must be > 0, got {scale.tolist()}")
        n, r, idx = self.num_worlds, self.robot, self._qd_idx
        s = scale[:, None]
        wp.to_torch(self.model.joint_target_ke).view(n, self._dofs)[:, idx] = r.kp * s
        wp.to_torch(self.model.joint_target_kd).view(n, self._dofs)[:, idx] = r.kd * s
        effort = torch.tensor(r.effort_limit, device=self.device)
        wp.to_torch(self.model.joint_effort_limit).view(n, self._dofs)[:, idx] = effort * s
        # Newton publishes the gains and the joints' torque limits, but leaves the force range of a
        # joint-target actuator as compiled from the MJCF: scale that on the MuJoCo-Warp model itself
        wp.to_torch(self.solver.mjw_model.actuator_forcerange).copy_(self._nominal_forcerange * scale[:, None, None])
        self.motor_strength.copy_(scale)
        with self._scope():
            self.solver.notify_model_changed(newton.ModelFlags.JOINT_DOF_FORCE_PROPERTIES)

    def _per_world(self, values: torch.Tensor, name: str) -> torch.Tensor:
        values = torch.as_tensor(values, dtype=torch.float32, device=self.device)
        if tuple(values.shape) != (self.num_worlds,):
            raise ValueError(f"{name} must have shape ({self.num_worlds},), got {tuple(values.shape)}")
        if not bool(torch.isfinite(values).all()):
            raise ValueError(f"{name} must be finite, got {values.tolist()}")
        return values

    def terrain_height(self, xy: torch.Tensor) -> torch.Tensor:
        """Ground height [m] of each world under the points ``xy`` ``(N, 2)`` (world frame)."""
        return self.terrain.height_at(xy, self.slope_angle, self.slope_heading, heights=self._hfield)


def _quat_conj(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([-q[..., 0:3], q[..., 3:4]], dim=-1)
