"""The generic env core: the step order, auto-reset, frame stacks and rsl_rl's VecEnv contract.

A task env (`AstroEnv`) fills in the MDP through the hooks below; the core owns what every batched robot env
does the same way (legged_gym's and mjlab's `step`). One `step()` runs, in this order:
  1. `_act(actions)`: check and map the actions, step the simulation backend; -> diverged (N,)
  2. `_post_physics(diverged)`: derive the MDP state from the backend's arrays
  3. `_evaluate_step()`: count the step, terminations, rewards; -> time_outs, dones (N,)
  4. for the envs that ended: `_final_observations` (if kept), `_finish_episodes` (episode logs), `_reset_envs`,
     `_derive_reset`
  5. `_step_frames()`, `_corrupt_frames()`: this step's frames (noise added), pushed on the stacks (a reset
     env's first frame is its start state)
  6. `_after_step(log)`: curriculum and metrics; `_check_outputs()`
"""

from __future__ import annotations

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from astrostab.envs.observations import FrameStack


class BatchedEnv(VecEnv):
    """N worlds with `actor` / `critic` frame stacks; subclasses implement the MDP hooks named in the module doc."""

    def _init_core(self, num_envs: int, device: str, frames: dict[str, tuple[int, int]]) -> None:
        """Stacks of `frames[group] = (frames, dim)` per observation group, their frame buffers, the counters."""
        self.num_envs, self.device = num_envs, device
        self.stacks = {g: FrameStack(num_envs, k, dim, device) for g, (k, dim) in frames.items()}
        self.frame_bufs = {g: torch.zeros(num_envs, dim, device=device) for g, (_, dim) in frames.items()}
        self._stack_frames = tuple((self.stacks[g], self.frame_bufs[g]) for g in frames)  # bound once for the step
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.common_step_counter = 0
        self.keep_final_obs = False
        """Put the last observation and base state of finished envs in extras (Gymnasium, recording)."""

    # ------------------------------------------------------------------ VecEnv contract
    def get_observations(self) -> TensorDict:
        """Current observations per group, oldest frame first: (N, frames * dim) each. Copies, not views of the
        stacks: a consumer may hold them across a step (rsl_rl's PPO stores the observation it acted on only
        after the next step), and that step's resets rewrite the frames the stacks' old and new windows share."""
        return TensorDict({g: s.current.clone() for g, s in self.stacks.items()}, batch_size=[self.num_envs],
                          device=self.device)

    def reset(self) -> tuple[TensorDict, dict]:
        """Reset every env."""
        self._on_full_reset()
        self.reset_envs(torch.arange(self.num_envs, device=self.device))
        return self.get_observations(), {}

    def reset_envs(self, ids: torch.Tensor) -> None:
        """Start new episodes in envs `ids` now (also for adapters that reset outside `step()`)."""
        self._reset_envs(ids)
        self._refresh_observations(ids)

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        """Apply actions (N, num_actions) in [-1, 1]; returns observations, rewards (N,), dones (N,), extras."""
        # torch's OpenMP workers busy-wait after each op and would steal the cores the simulator's threads
        # need; the MDP maths on (N, <100) tensors gains nothing from them.
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._step(actions)
        finally:
            torch.set_num_threads(threads)

    def _step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        diverged = self._act(actions)
        self._post_physics(diverged)
        self.common_step_counter += 1
        time_outs, dones = self._evaluate_step()
        extras = {"time_outs": time_outs, "log": self._log_step()}
        done_ids = dones.nonzero(as_tuple=False).squeeze(-1)
        if done_ids.numel() > 0:
            if self.keep_final_obs:
                extras.update(self._final_observations(done_ids))
            extras["log"].update(self._finish_episodes(done_ids))
            self._reset_envs(done_ids)
            self._derive_reset(done_ids)
        self._step_frames()
        self._corrupt_frames()
        for stack, frame in self._stack_frames:
            stack.push(frame)
        if done_ids.numel() > 0:
            for stack, frame in self._stack_frames:
                stack.reset(done_ids, frame[done_ids])
        self._after_step(extras["log"])
        self._check_outputs()
        return self.get_observations(), self.rew_buf, dones, extras

    def _refresh_observations(self, ids: torch.Tensor) -> None:
        """Clear the stacks of freshly reset envs `ids` and start them with their first frame."""
        self._derive_reset(ids)
        self._frames()
        self._corrupt_frames()
        for stack, frame in self._stack_frames:
            stack.reset(ids, frame[ids])

    def _core_state_dict(self) -> dict:
        """The core's part of the env state: counters and stacks."""
        return {
            "common_step_counter": self.common_step_counter,
            "episode_length_buf": self.episode_length_buf.clone(),
            **{f"{g}_stack": s.current.clone() for g, s in self.stacks.items()},
        }

    def _load_core_state_dict(self, state: dict) -> None:
        self.common_step_counter = int(state["common_step_counter"])
        self.episode_length_buf.copy_(state["episode_length_buf"])
        for g, s in self.stacks.items():
            s.load(state[f"{g}_stack"])

    # ------------------------------------------------------------------ hooks of the task's MDP
    def _on_full_reset(self) -> None:
        """Before every env is reset at once (e.g. forget partial statistics)."""

    def _act(self, actions: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _post_physics(self, diverged: torch.Tensor) -> None:
        raise NotImplementedError

    def _evaluate_step(self) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def _derive_reset(self, ids: torch.Tensor) -> None:
        raise NotImplementedError

    def _reset_envs(self, ids: torch.Tensor) -> None:
        raise NotImplementedError

    def _frames(self) -> None:
        """This step's frames for every env into `frame_bufs` (eager)."""
        raise NotImplementedError

    def _step_frames(self) -> None:
        self._frames()

    def _corrupt_frames(self) -> None:
        """Observation noise on this step's frames, before they are pushed (none by default)."""

    def _finish_episodes(self, ids: torch.Tensor) -> dict:
        return {}

    def _final_observations(self, ids: torch.Tensor) -> dict:
        return {}

    def _log_step(self) -> dict:
        return {}

    def _after_step(self, log: dict) -> None:
        """After the frames are pushed: curriculum updates and metrics into `log`."""

    def _check_outputs(self) -> None:
        """Fail loudly on non-finite rewards or observations."""
