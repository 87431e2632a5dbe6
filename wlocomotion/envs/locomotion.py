"""Shared TorchRL plumbing for environments backed by a :class:`~wlocomotion.sim.BatchedWorld`.

Subclasses implement :meth:`LocomotionEnv._observations`, :meth:`LocomotionEnv._reward`,
:meth:`LocomotionEnv._fallen`, :meth:`LocomotionEnv._apply_action` and the spec of their observation
groups; this class owns the episode counters, the ``"_reset"`` mask, seeding and the done flags, so
every robot's env follows the same contract: reward ``(N, 1)``, ``done``/``terminated``/``truncated``
``(N, 1)`` bool, ``is_init`` ``(N, 1)`` bool set on the first step of every episode (what TorchRL's
``InitTracker`` writes, so that collectors need no transform for it), a partial reset that touches only the
masked rows, and no host synchronisation in ``_step`` (nor in :meth:`LocomotionEnv.maybe_reset` with
``masked_reset``).
"""

from __future__ import annotations

import abc
import time
import warnings

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from ..sim import BatchedWorld
from ..utils.capture import gc_paused

__all__ = ["LocomotionEnv", "prepare_env_step"]


class LocomotionEnv(EnvBase):
    """Base class: a batched TorchRL env with ``batch_size=[num_envs]`` over one :class:`BatchedWorld`.

    Args:
        world: The simulator, one world per env.
        max_episode_steps: Episode time-out [control steps]; the episode is *truncated* there.
        action_dim: Size of the action vector.
        action_clip: Actions are clipped to ``[-action_clip, action_clip]`` (also the spec's bounds).
        observation_sizes: ``{group name: size}`` of the flat float observation groups.
        use_cuda_graph: On CUDA, replay the per-step torch work as CUDA graphs. Subclasses must then
            keep every tensor their hooks read or write in place (``copy_``, never rebinding).
    """

    compile_step: bool = True
    """With CUDA graphs: compile the torch work before and after the physics with ``torch.compile``
    before recording it, so that its ~150 small elementwise kernels become a few fused ones (each tiny
    kernel costs microseconds of GPU time even inside a graph). Set it to False on an instance before its
    first step to record the eager kernels; if compiling fails (no Triton), the eager kernels are kept."""

    masked_reset: bool = False
    """How :meth:`maybe_reset` (called by ``step_and_maybe_reset``, so by TorchRL's collectors) resets the rows
    that are done. False: TorchRL's ``EnvBase.maybe_reset``, which reads ``done.any()`` back to the host and
    resets only when it is true. True: a masked reset on every step, which never reads ``done`` back (on CUDA
    recorded as CUDA graphs). Both give the same states and observations; the masked reset draws the reset's
    random numbers on every step, so its random streams differ. In PPO at 4096 ``GaitTrotEnv`` robots on an
    H100 the recorded masked reset collected a batch in a third of the time of TorchRL's reset; run eagerly it
    is the slower one (docs/performance.md)."""

    def __init__(
        self,
        world: BatchedWorld,
        *,
        max_episode_steps: int,
        action_dim: int,
        action_clip: float,
        observation_sizes: dict[str, int],
        use_cuda_graph: bool = True,
    ):
        n = world.num_worlds
        super().__init__(device=world.device, batch_size=torch.Size([n]))
        self.world = world
        self.num_envs = n
        self.max_episode_steps = int(max_episode_steps)
        self.action_dim = int(action_dim)
        self.action_clip = float(action_clip)
        self.episode_step = torch.zeros(n, dtype=torch.long, device=self.device)
        """``(N,)`` control steps since the last reset."""
        self.last_action = torch.zeros(n, action_dim, device=self.device)
        """``(N, action_dim)`` the last (clipped, finite) action."""
        self._action_in = torch.zeros(n, action_dim, device=self.device)
        self._clean_action = torch.zeros(n, action_dim, device=self.device)
        self.use_cuda_graph = bool(use_cuda_graph) and self.device.type == "cuda"
        """Replay the per-step torch work as CUDA graphs (CUDA only; see ``_capture_step_graphs``)."""
        self._step_replays = None  # replays of the recorded step (see _capture_step_graphs)
        self._not_init = torch.zeros(n, 1, dtype=torch.bool, device=self.device)  # "is_init" of a stepped row
        self._reset_obs_fn = None  # _observations as the resets call it (compiled on CUDA, see _reset_observations)
        self._reset_mask = torch.zeros(n, dtype=torch.bool, device=self.device)  # the rows a recorded reset resets
        # the world's reset randomisation of this reset (joint offsets, yaw), drawn by _draw_reset_random
        self._u_world = (torch.zeros_like(world.init_joint_pos), torch.zeros(n, device=self.device))
        self.reset_friction_range: tuple[float, float] | None = None
        """Friction drawn U(low, high) for each reset row (set by subclasses that randomise it), from
        ``_u_friction`` ``(N,)``, which their :meth:`_draw_reset_random` fills; None: friction stays."""
        self.reset_friction_log = False
        """Draw the reset friction log-uniformly in :attr:`reset_friction_range` (low > 0) instead."""
        self._u_friction = torch.zeros(n, device=self.device)
        self._reset_graphs = self._reset_out = None  # the recorded masked reset (see _capture_reset_graphs)
        self._make_specs(observation_sizes)

    def _make_specs(self, observation_sizes: dict[str, int]) -> None:
        n, dev = self.num_envs, self.device
        self.observation_spec = Composite(
            {k: Unbounded(shape=(n, size), dtype=torch.float32, device=dev) for k, size in observation_sizes.items()},
            shape=(n,),
            device=dev,
        )
        self.observation_spec["is_init"] = Categorical(2, shape=(n, 1), dtype=torch.bool, device=dev)
        self.action_spec = Bounded(
            low=-self.action_clip, high=self.action_clip, shape=(n, self.action_dim), dtype=torch.float32, device=dev
        )
        self.reward_spec = Unbounded(shape=(n, 1), dtype=torch.float32, device=dev)
        self.done_spec = Composite(
            done=Categorical(2, shape=(n, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(n, 1), dtype=torch.bool, device=dev),
            shape=(n,),
            device=dev,
        )

    # ------------------------------------------------------------------ hooks for subclasses
    @abc.abstractmethod
    def _observations(self) -> dict[str, torch.Tensor]:
        """``{group: (N, size)}`` observations of the current state."""

    @abc.abstractmethod
    def _reward(self, action: torch.Tensor) -> torch.Tensor:
        """``(N,)`` reward of the step that just happened, given its clipped finite ``action``."""

    @abc.abstractmethod
    def _fallen(self) -> torch.Tensor:
        """``(N,)`` bool fall termination."""

    @abc.abstractmethod
    def _apply_action(self, action: torch.Tensor) -> None:
        """Turn a clipped ``(N, action_dim)`` action (NaN rows allowed) into ``world.write_targets(...)``."""

    def _draw_random(self) -> None:
        """Fill the static buffers of this step's random numbers (runs outside the CUDA graphs, so
        that every replay gets fresh numbers from the env's own generators)."""

    def _draw_reset_random(self) -> None:
        """Draw the random numbers of a reset (for every row; the reset uses the masked ones) into static
        buffers that :meth:`_reset_world` and :meth:`_on_reset` read. Runs outside any recorded graph."""

    def _reset_world(self, mask: torch.Tensor) -> None:
        """Write the initial world state of the rows in ``mask`` ``(N,)`` (torch ops only, with the numbers of
        :meth:`_draw_reset_random`); the world's solver reset (``launch_reset``) runs after it."""
        self.world.write_reset_state(mask)

    def _write_reset_friction(self, mask: torch.Tensor) -> None:
        """With :attr:`reset_friction_range`: write the friction of the ``mask`` rows (the others keep theirs)."""
        if self.reset_friction_range is not None:
            lo, hi = self.reset_friction_range
            u = self._u_friction
            mu = lo * (hi / lo) ** u if self.reset_friction_log else lo + (hi - lo) * u
            self.world.write_friction(torch.where(mask, mu, self.world.friction))

    def _after_world_reset(self) -> None:
        """Solver work of a reset after the world's reset graph, outside the recorded graphs: the solver's
        refresh of the friction written by :meth:`_write_reset_friction`."""
        if self.reset_friction_range is not None:
            self.world.notify_friction()

    def _on_reset(self, mask: torch.Tensor) -> None:
        """Reset per-env state of the subclass (commands, clocks) for the rows in ``mask`` ``(N,)``, after the
        world's reset (torch ops only, with the numbers of :meth:`_draw_reset_random`)."""

    def _step_state(self) -> list[torch.Tensor]:
        """Tensors that one step updates in place (subclasses add theirs, e.g. clocks and commands).

        Graph capture runs the step twice as warm-up; these are saved before and restored after, so
        that capturing does not advance the env.
        """
        return [self.last_action, self.episode_step]

    # ------------------------------------------------------------------ EnvBase
    def _pre_physics(self) -> None:
        """Action processing of one step, reading the static ``self._action_in`` (torch ops only)."""
        action = self._action_in
        finite = torch.isfinite(action).all(dim=1, keepdim=True)
        clipped = torch.where(finite, action, torch.nan).clamp(-self.action_clip, self.action_clip)
        self._apply_action(clipped)  # NaN rows stay NaN: the world holds them and flags/resets the world
        self._clean_action.copy_(torch.where(finite, clipped, 0.0))

    def _post_physics(self) -> dict[str, torch.Tensor]:
        """Everything after the physics: flags, reward, counters, done, observations (torch ops only)."""
        self.world.read_flags()
        reward = self._reward(self._clean_action)
        self.last_action.copy_(self._clean_action)
        self.episode_step += 1
        nonfinite = self.world.nonfinite
        terminated = self._fallen() | nonfinite
        truncated = self.episode_step >= self.max_episode_steps
        out = dict(self._observations())
        out["reward"] = torch.where(nonfinite, 0.0, reward).unsqueeze(-1)
        out["terminated"] = terminated.unsqueeze(-1)
        out["truncated"] = truncated.unsqueeze(-1)
        out["done"] = (terminated | truncated).unsqueeze(-1)
        out["is_init"] = self._not_init
        return out

    def _capture_step_graphs(self) -> None:
        """Record the torch work before and after the physics as two CUDA graphs (CUDA only).

        Each env step is then three graph launches (pre, Warp physics, post) instead of a few hundred
        small kernel launches; the state it reads lives in static buffers updated in place.
        """
        eager = (self._pre_physics, self._post_physics)

        def record(pre, post):
            return self._record((pre, post), lambda: self._without_advancing(lambda: self._warm_up(pre, post)))

        first = tuple(torch.compile(f, dynamic=False) for f in eager) if self.compile_step else eager
        try:
            replays, outs = record(*first)
        except Exception as e:  # torch.compile needs Triton on CUDA: record the eager kernels instead
            if not self.compile_step:
                raise
            warnings.warn(
                f"torch.compile of the env step failed ({type(e).__name__}: {e}); recording the eager kernels",
                RuntimeWarning,
                stacklevel=2,
            )
            replays, outs = record(*eager)
        self._step_replays, self._post_out = replays, outs[1]

    def prepare_step(self) -> float:
        """Compile and record the step's CUDA graphs now instead of in the first :meth:`step`; returns the seconds
        it took (0 on the CPU, without ``use_cuda_graph`` or once recorded).

        The trainers call it before their clock starts: like the Warp kernels, which are compiled when the
        world is built, the step's ``torch.compile`` is a one-time cost (seconds, more with a cold kernel
        cache), not training time. The env's state does not advance.
        """
        if not self.use_cuda_graph or self._step_replays is not None:
            return 0.0
        t0 = time.perf_counter()
        with torch.no_grad():  # as inside TorchRL's collectors, where the first step would have recorded them
            self._capture_step_graphs()
            self._reset_observations()  # compiles the resets' observations too (pure: nothing advances)
            if self.masked_reset and self._reset_graphs is None:
                self._capture_reset_graphs()
        torch.cuda.synchronize(self.device)
        return time.perf_counter() - t0

    @staticmethod
    def _warm_up(pre, post) -> None:
        for _ in range(2):
            pre()
            post()

    def _without_advancing(self, fn) -> None:
        """Run ``fn`` and restore :meth:`_step_state` afterwards (the physics state is not touched)."""
        state = self._step_state()
        saved = [t.clone() for t in state]
        try:
            fn()
        finally:
            for t, v in zip(state, saved):
                t.copy_(v)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if tuple(action.shape) != (self.num_envs, self.action_dim):
            raise ValueError(f"action must have shape ({self.num_envs}, {self.action_dim}), got {tuple(action.shape)}")
        if action.device != self.device:
            raise ValueError(f"action is on {action.device}, the env is on {self.device}")
        self._action_in.copy_(action)
        self._draw_random()
        if self.use_cuda_graph:
            if self._step_replays is None:
                self._capture_step_graphs()
            pre, post = self._step_replays
            pre()
            self.world.simulate()
            post()
            out = self._post_out
        else:
            self._pre_physics()
            self.world.simulate()
            out = self._post_physics()
        # clone: the graphs' outputs are static buffers that the next step overwrites
        return TensorDict(out, batch_size=self.batch_size, device=self.device).clone()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        else:
            mask = mask.reshape(self.num_envs).to(torch.bool)
        if tensordict is not None and not bool(mask.any()):  # nothing to reset
            return self._reset_output(torch.zeros_like(mask))
        self._reset_rows(mask)
        return self._reset_output(mask)

    def _reset_rows(self, mask: torch.Tensor) -> None:
        """Reset the world, the counters and the subclass state of the rows in ``mask`` ``(N,)`` (no host sync)."""
        self._draw_reset_random()
        self._reset_before_solver(mask)
        self.world.launch_reset()
        self._after_world_reset()
        self._on_reset(mask)

    def _reset_before_solver(self, mask: torch.Tensor) -> None:
        self._reset_world(mask)
        self.episode_step.masked_fill_(mask, 0)
        self.last_action.masked_fill_(mask[:, None], 0.0)

    def _reset_after_solver(self) -> None:
        """What a recorded masked reset runs after the solver's: the subclass reset and the merged root."""
        mask = self._reset_mask
        self._on_reset(mask)
        for key, fresh in self._reset_observations().items():
            self._reset_out[key].copy_(_rows_where(mask, fresh, self._post_out[key]))
        for key in ("done", "terminated", "truncated"):
            self._reset_out[key].zero_()
        self._reset_out["is_init"].copy_(mask[:, None])

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Reset the rows whose ``"done"`` is set in ``tensordict`` (the root of the next step, from ``step_mdp``).

        With :attr:`masked_reset` the reset is masked and runs on every step: ``EnvBase.maybe_reset`` reads
        ``done.any()`` to the host first, which makes the host wait for the GPU to finish each step before it
        can queue the next one. The rows that are not done keep their state bit for bit and their entries of
        ``tensordict``. On CUDA with CUDA graphs, its torch work replays as two graphs around the world's
        solver reset (:meth:`_capture_reset_graphs`); ``tensordict`` must then be the root of this env's last
        step, whose values the graphs read from the step's static outputs.
        """
        if not self.masked_reset:
            return super().maybe_reset(tensordict)
        mask = tensordict.get("done").reshape(self.num_envs)
        if self.use_cuda_graph and self._post_out is not None and self._reset_graphs is None:
            self._capture_reset_graphs()
        if self._reset_graphs:  # recorded: the root is this env's last step's output (its static buffers)
            return self._static_masked_reset(tensordict, mask, *self._reset_graphs)
        self._reset_rows(mask)
        for key, fresh in self._reset_output(mask).items():
            old = tensordict.get(key, None)
            tensordict.set(key, fresh if old is None else _rows_where(mask, fresh, old))
        return tensordict

    def _static_masked_reset(self, tensordict: TensorDictBase, mask: torch.Tensor, before, after) -> TensorDictBase:
        """The recorded masked reset: ``before()`` and ``after()`` replay (or run) :meth:`_reset_before_solver`
        on :attr:`_reset_mask` and :meth:`_reset_after_solver`, which write the root into static buffers."""
        self._reset_mask.copy_(mask)
        self._draw_reset_random()
        before()
        self.world.launch_reset()
        self._after_world_reset()
        after()
        for key, value in self._reset_out.items():
            tensordict.set(key, value.clone())  # the graphs' outputs are static buffers
        return tensordict

    def _capture_reset_graphs(self) -> None:
        """Record the torch work of a masked reset as two CUDA graphs, before and after the world's solver
        reset (CUDA only, after the step's graphs: the merged root reads their static outputs).

        The warm-up runs them with no row masked, which leaves every state as it is.
        """
        self._reset_mask.zero_()
        self._reset_out = {k: torch.empty_like(v) for k, v in self._post_out.items() if k != "reward"}
        try:
            self._reset_graphs, _ = self._record(
                (lambda: self._reset_before_solver(self._reset_mask), self._reset_after_solver)
            )
        except Exception as e:  # a reset hook that cannot be recorded: the masked reset runs eagerly
            warnings.warn(
                f"recording the masked reset failed ({type(e).__name__}: {e}); it runs eagerly", RuntimeWarning, 2
            )
            self._reset_graphs = ()

    def _record(self, fns, warm_up=None) -> tuple[tuple, list]:
        """Record each of ``fns`` as a CUDA graph, in order, after ``warm_up()`` (default: two rounds of them)
        on a side stream, as ``torch.cuda.graph`` requires; returns their replay methods and what each
        returned while it was recorded (its static outputs)."""
        side = torch.cuda.Stream(self.device)
        side.wait_stream(torch.cuda.current_stream(self.device))
        with torch.cuda.stream(side):
            if warm_up is not None:
                warm_up()
            else:
                for _ in range(2):
                    for fn in fns:
                        fn()
        torch.cuda.current_stream(self.device).wait_stream(side)
        replays, outs = [], []
        with gc_paused():
            for fn in fns:
                graph = torch.cuda.CUDAGraph()
                with torch.cuda.graph(graph):
                    outs.append(fn())
                replays.append(graph.replay)
        return tuple(replays), outs

    def randomize_episode_steps(self, generator: torch.Generator | None = None) -> None:
        """Spread the episode clocks: set every robot's ``episode_step`` to a uniform integer in
        ``[0, max_episode_steps)``, so that the time-outs of robots reset together come at different steps.

        Without it all robots of a fresh batch time out on the same step, and every
        ``max_episode_steps`` the training batch is made of start-ups only (legged_gym's
        ``init_at_random_ep_len`` does the same). Call it after a reset, outside CUDA-graph capture.

        Args:
            generator: Optional torch generator on the env's device (default: the global one).
        """
        self.episode_step.copy_(
            torch.randint(0, self.max_episode_steps, (self.num_envs,), device=self.device, generator=generator)
        )

    def _reset_observations(self) -> dict[str, torch.Tensor]:
        """:meth:`_observations` for the resets: compiled with ``torch.compile`` on CUDA (with CUDA graphs and
        :attr:`compile_step`), as the step's are (a reset of a few rows computes the observations of all)."""
        if self._reset_obs_fn is None:
            if not (self.use_cuda_graph and self.compile_step):
                self._reset_obs_fn = self._observations
                return self._reset_obs_fn()
            try:
                self._reset_obs_fn = torch.compile(self._observations, dynamic=False)
                return self._reset_obs_fn()
            except Exception as e:  # no Triton: the eager kernels
                warnings.warn(
                    f"torch.compile of the reset observations failed ({type(e).__name__}: {e}); running them eagerly",
                    RuntimeWarning,
                    stacklevel=2,
                )
                self._reset_obs_fn = self._observations
        return self._reset_obs_fn()

    def _reset_output(self, mask: torch.Tensor) -> TensorDictBase:
        """The observations of every row, done flags cleared, and ``is_init`` set on the ``mask`` ``(N,)`` rows."""
        out = TensorDict(self._reset_observations(), batch_size=self.batch_size, device=self.device)
        false = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        out.update(
            {"done": false, "terminated": false.clone(), "truncated": false.clone(), "is_init": mask[:, None].clone()}
        )
        return out

    def _set_seed(self, seed: int | None) -> None:
        if seed is not None:
            self.world.seed(int(seed))
            self._rng_seeded(int(seed))

    def _rng_seeded(self, seed: int) -> None:
        """Subclass hook called after :meth:`set_seed` reseeds the world's generator."""


def _rows_where(mask: torch.Tensor, fresh: torch.Tensor, old: torch.Tensor) -> torch.Tensor:
    """``fresh`` in the rows of ``mask`` ``(N,)``, ``old`` in the others (tensors of shape ``(N, ...)``)."""
    return torch.where(mask.reshape(-1, *([1] * (fresh.ndim - 1))), fresh, old)


def prepare_env_step(env) -> float:
    """:meth:`LocomotionEnv.prepare_step` of ``env`` (or of the env a ``TransformedEnv`` wraps); 0 for other
    envs. Returns the seconds it took."""
    prepare = getattr(getattr(env, "base_env", env), "prepare_step", None)
    return float(prepare()) if prepare is not None else 0.0
