"""The deployable student: execution-layer MLP + decision layer (estimator, centroid adapter) in one module.

:class:`StudentPolicy` reads only what a robot senses — the 57-dim ``"policy"`` observation of
:class:`~wlocomotion.envs.GaitTrotEnv` — and keeps everything else inside:

* a rolling history of the last ``L`` paper states ``s_t = obs[:, 0:37]`` (oldest first) with its
  validity mask, cleared by ``reset()``;
* every ``decision_every`` calls (10 Hz at a 100 Hz control rate, the first call included), the
  :class:`~wlocomotion.modules.estimator.TerrainEstimator` updates ``(μ_est, d_slid)``, which are
  held in between, and (``adaptive``) the :class:`~wlocomotion.modules.adapter.CentroidAdapter`
  turns ``d_slid`` into the height command ``h_cmd``;
* the estimator's LSTM is *pipelined* over the control steps (when ``L`` is a multiple of
  ``decision_every``): each call advances the LSTM of the next decision's window by
  ``L / decision_every`` entries (5 of 50), so a decision step runs only attention and heads. The
  result equals the estimator run on the whole window (to float rounding) and no call pays for
  the 50-step LSTM — on one CPU thread that is what kept the 10 Hz steps above 1 ms. Why it is
  exact: the window of the decision at call T is ``s_{T−49} … s_T``; chunk ``j`` (entries
  ``5j … 5j+4``, i.e. ``s_{T−49+5j} … s_{T−45+5j}``) is run at call ``T−9+j``, when its newest
  state (``T−45+5j ≤ T−9+j``) is already in the history. Rows that were just reset start the
  window from the LSTM's state after the zero (pre-episode) entries, as the full run would;
* with ``adaptive``, the h_com entry of the observation (``obs[:, 34]``) is replaced by ``h_cmd``
  before the MLP sees it (the env / robot must then run that command: read :meth:`height_command`);
* the MLP maps ``[obs, μ_est, d_slid / slide_unit]`` (normalised) to the action.

The module is TorchScript-scriptable; ``policy(obs)`` advances the internal state by one control step.
"""

from __future__ import annotations

import torch
from torch import nn

from .adapter import CentroidAdapter
from .estimator import TerrainEstimator
from .policies import RunningNorm

__all__ = ["StudentPolicy", "load_student", "H_COM_INDEX", "COMMAND_SLICE"]

H_COM_INDEX = 34
"""Index of the h_com command in ``"policy"`` (c_t = (f, h_com, h_foot, t) at 33..36)."""
COMMAND_SLICE = (30, 33)
"""(start, stop) of (v_x, v_y, ω_z) in ``"policy"``."""


class StudentPolicy(nn.Module):
    """Stateful observable-only policy (module docstring).

    Args:
        estimator: A trained terrain estimator (its weights are frozen here).
        adapter: The centroid adapter (its batch size = the number of robots served).
        obs_dim: Observation size (57).
        action_dim: Action size (12).
        hidden: MLP hidden sizes.
        history_length: L (50).
        decision_every: Control steps per decision step (10).
        adaptive: Replace the observation's h_com by the adapter's command.
        slide_unit: Scale of ``d_slid`` in the MLP input [m].
    """

    def __init__(
        self,
        estimator: TerrainEstimator,
        adapter: CentroidAdapter,
        *,
        obs_dim: int = 57,
        action_dim: int = 12,
        hidden: tuple[int, ...] = (512, 256, 128),
        history_length: int = 50,
        decision_every: int = 10,
        adaptive: bool = True,
        slide_unit: float = 0.01,
    ):
        super().__init__()
        self.estimator, self.adapter = estimator, adapter
        for p in self.estimator.parameters():
            p.requires_grad_(False)
        batch = adapter.h_cmd.shape[0]
        self.decision_every, self.adaptive, self.slide_unit = int(decision_every), bool(adaptive), float(slide_unit)
        self.state_dim = 37
        self.norm = RunningNorm(obs_dim + 2)
        layers: list[nn.Module] = []
        size = obs_dim + 2
        for h in hidden:
            layers += [nn.Linear(size, h), nn.ELU()]
            size = h
        layers.append(nn.Linear(size, action_dim))
        self.mlp = nn.Sequential(*layers)
        self.register_buffer("history", torch.zeros(batch, history_length, 37))
        self.register_buffer("count", torch.zeros(batch, dtype=torch.long))
        self.register_buffer("steps", torch.zeros(batch, dtype=torch.long))
        self.register_buffer("estimate", torch.zeros(batch, 2))
        self.register_buffer("index", torch.arange(history_length))
        hidden_lstm = estimator.lstm.hidden_size
        self.pipelined = history_length % self.decision_every == 0
        self.chunk = history_length // self.decision_every if self.pipelined else history_length
        self.register_buffer("lstm_h", torch.zeros(1, batch, hidden_lstm))
        self.register_buffer("lstm_c", torch.zeros(1, batch, hidden_lstm))
        self.register_buffer("lstm_out", torch.zeros(batch, history_length, hidden_lstm))

    RUNTIME_STATE = ("history", "count", "steps", "estimate", "index", "lstm_h", "lstm_c", "lstm_out")
    """Per-robot buffers (sized for the batch) in the state dict, next to the weights."""

    def weights(self) -> dict[str, torch.Tensor]:
        """The state dict without the per-robot buffers and the adapter's state: what ``student.pt`` holds
        (with 4096 robots the buffers are ~100 MB, the weights ~1.5 MB)."""
        return {k: v for k, v in self.state_dict().items() if not self.is_runtime_state(k)}

    def load_weights(self, state: dict[str, torch.Tensor]) -> None:
        """Load :meth:`weights` (runtime-state keys in ``state`` are ignored; the buffers keep this batch).

        Raises:
            ValueError: If a weight is missing or ``state`` has keys this student does not have.
        """
        missing, unexpected = self.load_state_dict(
            {k: v for k, v in state.items() if not self.is_runtime_state(k)}, strict=False
        )
        missing = [k for k in missing if not self.is_runtime_state(k)]
        if missing or unexpected:
            raise ValueError(f"weights do not fit this student: missing {missing}, unexpected {unexpected}")

    @staticmethod
    def is_runtime_state(key: str) -> bool:
        """True for a state-dict key of a per-robot buffer or of the adapter's state."""
        return key in StudentPolicy.RUNTIME_STATE or key.startswith("adapter.")

    def for_batch(self, batch: int) -> StudentPolicy:
        """A copy serving ``batch`` robots (weights and normaliser shared by value, state cleared)."""
        import copy

        new = copy.deepcopy(self)
        new.estimator.lstm.flatten_parameters()  # a deep copy breaks cuDNN's single weight buffer (a re-pack per call)
        L = self.history.shape[1]
        new.history = torch.zeros(batch, L, 37, device=self.history.device)
        new.count = torch.zeros(batch, dtype=torch.long, device=self.history.device)
        new.steps = torch.zeros(batch, dtype=torch.long, device=self.history.device)
        new.estimate = torch.zeros(batch, 2, device=self.history.device)
        new.lstm_h = torch.zeros(1, batch, self.lstm_h.shape[2], device=self.history.device)
        new.lstm_c = torch.zeros_like(new.lstm_h)
        new.lstm_out = torch.zeros(batch, L, self.lstm_h.shape[2], device=self.history.device)
        new.adapter.history = torch.zeros(batch, new.adapter.window, device=self.history.device)
        new.adapter.count = torch.zeros(batch, dtype=torch.long, device=self.history.device)
        new.adapter.h_cmd = torch.full((batch,), new.adapter.h_base, device=self.history.device)
        return new

    @torch.jit.export
    def reset(self, mask: torch.Tensor) -> None:
        """Clear the history, estimates and height command of the robots in ``mask`` ``(B,)`` bool."""
        self.history.masked_fill_(mask[:, None, None], 0.0)
        self.count.masked_fill_(mask, 0)
        self.steps.masked_fill_(mask, 0)
        self.estimate.masked_fill_(mask[:, None], 0.0)
        self.adapter.reset(mask)

    @torch.jit.export
    def height_command(self) -> torch.Tensor:
        """``(B,)`` the adapter's current h_com command [m] (offset from the nominal height)."""
        return self.adapter.h_cmd.clone()

    @torch.jit.export
    def observe(self, obs: torch.Tensor) -> torch.Tensor:
        """Advance the internal state by one control step and return the MLP input ``(B, obs_dim + 2)``."""
        s = obs[:, 0:37]
        self.history.copy_(torch.cat([self.history[:, 1:], s.unsqueeze(1)], dim=1))
        L = self.history.shape[1]
        self.count.copy_((self.count + 1).clamp(max=L))
        phase = torch.remainder(self.steps, self.decision_every)
        decide = phase == 0
        fresh = self.steps == 0
        flags = torch.stack([decide.any(), fresh.any()]).cpu()  # one host sync per call for both branches
        if self.pipelined:
            self._advance_lstm(phase, fresh, bool(flags[1]))
        if bool(flags[0]):
            mask = self.index.unsqueeze(0) >= (L - self.count).unsqueeze(1)
            if self.pipelined:
                mu, slide = self.estimator.head(self.lstm_out, mask, obs[:, 30:33])
            else:
                mu, slide = self.estimator(self.history, mask, obs[:, 30:33])
            self.estimate.copy_(torch.where(decide.unsqueeze(-1), torch.cat([mu, slide], dim=-1), self.estimate))
            if self.adaptive:
                self.adapter(self.estimate[:, 1], decide, self.estimate[:, 0])
        self.steps.add_(1)
        x = obs.clone()
        if self.adaptive:
            x[:, 34] = self.adapter.h_cmd
        return torch.cat([x, self.estimate[:, 0:1], self.estimate[:, 1:2] / self.slide_unit], dim=-1)

    def _advance_lstm(self, phase: torch.Tensor, fresh: torch.Tensor, any_fresh: bool) -> None:
        """Run chunk ``j = (phase − 1) mod d`` of the in-flight window through the LSTM (class docstring).

        ``fresh`` ``(B,)`` marks rows at their first step since a reset; ``any_fresh`` is ``fresh.any()``.
        """
        d, c = self.decision_every, self.chunk
        width = self.history.shape[2]
        j = torch.remainder(phase + d - 1, d)
        if any_fresh:  # just reset: the window's first (d − 1)·c entries are zeros
            zeros = torch.zeros(1, (d - 1) * c, width, device=self.history.device, dtype=self.history.dtype)
            z_out, (z_h, z_c) = self.estimator.lstm(zeros)
            self.lstm_h.copy_(torch.where(fresh[None, :, None], z_h, self.lstm_h))
            self.lstm_c.copy_(torch.where(fresh[None, :, None], z_c, self.lstm_c))
            self.lstm_out[:, : (d - 1) * c].copy_(
                torch.where(fresh[:, None, None], z_out, self.lstm_out[:, : (d - 1) * c])
            )
        start = (j == 0)[None, :, None]
        h0 = torch.where(start, torch.zeros_like(self.lstm_h), self.lstm_h)
        c0 = torch.where(start, torch.zeros_like(self.lstm_c), self.lstm_c)
        offsets = torch.arange(c, device=self.history.device).unsqueeze(0)
        pos = (d - 1 + j * (c - 1)).unsqueeze(1) + offsets  # history positions of the chunk (B, c)
        chunk = self.history.gather(1, pos.unsqueeze(-1).expand(-1, -1, width))
        out, (h, cc) = self.estimator.lstm(chunk, (h0, c0))
        self.lstm_h.copy_(h)
        self.lstm_c.copy_(cc)
        where = (j * c).unsqueeze(1) + offsets  # window entries of the chunk (B, c)
        self.lstm_out.scatter_(1, where.unsqueeze(-1).expand(-1, -1, out.shape[2]), out)

    def act(self, features: torch.Tensor) -> torch.Tensor:
        """Action ``(B, action_dim)`` from the MLP input of :meth:`observe`."""
        return self.mlp(self.norm(features))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.act(self.observe(obs))


def load_student(run_dir, batch: int, device: str = "cpu") -> StudentPolicy:
    """Rebuild an eager :class:`StudentPolicy` for ``batch`` robots from a distillation run folder
    (``student.pt`` + ``deploy.json`` as written by ``recipes/distill_student.py``)."""
    import json
    from pathlib import Path

    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "deploy.json").read_text())
    state = torch.load(run_dir / "student.pt", map_location=device, weights_only=True)
    est, ad = meta["estimator"], meta["estimator"]["adapter"]
    hidden_lstm = state["estimator.lstm.weight_hh_l0"].shape[1]
    estimator = TerrainEstimator(hidden=hidden_lstm)
    linear = sorted(int(k.split(".")[1]) for k in state if k.startswith("mlp.") and k.endswith(".weight"))
    hidden = tuple(state[f"mlp.{i}.weight"].shape[0] for i in linear[:-1])
    adapter = CentroidAdapter(
        batch,
        h_base=ad["h_base"],
        h_min=ad["h_min"],
        h_max=ad["h_max"],
        gain=ad["gain"],
        rate_max=ad["step_max"] / 0.1,
        dt=0.1,
        window=ad["window"],
        rule=ad.get("rule", "slide"),
        mu_ref=ad.get("mu_ref", 0.5),
    )
    student = StudentPolicy(
        estimator,
        adapter,
        hidden=hidden,
        history_length=est["history_length"],
        decision_every=est["decision_every"],
        adaptive=est["adaptive"],
    )
    try:
        student.load_weights(state)  # the per-robot buffers stay sized for `batch`
    except ValueError as e:
        raise ValueError(f"{run_dir}/student.pt: {e}") from None
    return student.to(device).eval()
