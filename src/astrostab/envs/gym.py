"""Gymnasium vector interface for users outside rsl_rl (numpy in, numpy out), registered for both tasks.

    env = gymnasium.make_vec("astrostab/Stabilize-v0", num_envs=64, preset="cpu", render_mode="rgb_array")
    env = NormalizeObservation(gymnasium.make_vec("astrostab/Stabilize-v0", num_envs=64, obs_group="actor"))

Autoreset is Gymnasium's default `NEXT_STEP` (what its wrappers, e.g. `NormalizeObservation`, expect): the step
that ends an episode returns its last observation, and the next `step()` resets that env and returns its first
observation with reward 0, ignoring its action. `autoreset_mode=SAME_STEP` resets within the ending step instead;
the last observation is then in `info["final_obs"]`, marked by `info["_final_obs"]`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode

from astrostab.envs.env import AstroEnv


def _autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    """An AutoresetMode from itself, its value ("NextStep") or its name ("next_step")."""
    if isinstance(mode, AutoresetMode):
        found = mode
    else:
        by_name = {m.name.lower(): m for m in AutoresetMode} | {m.value.lower(): m for m in AutoresetMode}
        found = by_name.get(str(mode).lower())
    if found not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
        raise ValueError(f"autoreset_mode must be next_step or same_step, got {mode!r}")
    return found


class GymVectorEnv(gym.vector.VectorEnv):
    """Wraps a AstroEnv: observations are dicts {"actor": (N, 1320), "critic": (N, 297)}."""

    def __init__(
        self,
        env: AstroEnv,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        obs_group: str | None = None,
    ):
        mode = _autoreset_mode(autoreset_mode)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env = env
        self.num_envs = env.num_envs
        self.render_mode = render_mode
        self.metadata = {"autoreset_mode": mode, "render_modes": ["rgb_array"], "render_fps": round(1 / env.dt)}
        env.keep_final_obs = True
        obs = env.get_observations()
        if obs_group not in (None, *obs.keys()):
            raise ValueError(f"obs_group must be None or one of {list(obs.keys())}, got {obs_group!r}")
        self.obs_group = obs_group
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (env.num_actions,), np.float32)
        boxes = {k: gym.spaces.Box(-np.inf, np.inf, (v.shape[1],), np.float32) for k, v in obs.items()}
        self.single_observation_space = boxes[obs_group] if obs_group else gym.spaces.Dict(boxes)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self._pending = np.zeros(self.num_envs, dtype=bool)  # NEXT_STEP: envs to reset on the next step
        self._renderer = None

    def _obs(self, obs) -> dict[str, np.ndarray]:
        return {k: v.cpu().numpy().copy() for k, v in obs.items()}

    def _out(self, obs: dict[str, np.ndarray]):
        """The dict of groups, or one group's array with `obs_group` (a Box, for Gymnasium's wrappers)."""
        return obs[self.obs_group] if self.obs_group else obs

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Reset every env; `seed` reseeds the start sampler."""
        if seed is not None:
            self.env.generator.manual_seed(seed)
        obs, _ = self.env.reset()
        self._pending[:] = False
        return self._out(self._obs(obs)), {}

    def step(self, actions):
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32), device=self.env.device)
        obs, rew, dones, extras = self.env.step(a)
        time_outs = extras["time_outs"].cpu().numpy()
        done = dones.cpu().numpy()
        out, reward = self._obs(obs), rew.cpu().numpy().copy()
        info: dict = {"reason": self.env.reason.cpu().numpy().copy()}
        if self.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP:
            ids = np.flatnonzero(done)
            if "final_obs" in extras:
                final = np.empty(self.num_envs, dtype=object)
                for j, i in enumerate(ids):
                    final[i] = self._out({k: v[j].cpu().numpy() for k, v in extras["final_obs"].items()})
                info["final_obs"], info["_final_obs"] = final, done.copy()
            return self._out(out), reward, done & ~time_outs, time_outs, info
        return self._next_step(out, reward, done, time_outs, extras, info)

    def _next_step(self, out, reward, done, time_outs, extras, info):
        """NEXT_STEP: envs that ended last step start over now (reward 0, flags false); those ending now
        return their last observation and are reset on the next call.

        The batched env already reset them within the ending step and has just stepped them once more; that
        step is discarded by a second reset, so the first observation returned is a fresh start's."""
        if "final_obs" in extras:  # the terminal frames, in the order of the finished envs
            ended = np.flatnonzero(done)
            for k in out:
                out[k][ended] = extras["final_obs"][k].cpu().numpy()
        pending = np.flatnonzero(self._pending)
        if len(pending):
            self.env.reset_envs(torch.as_tensor(pending, device=self.env.device))
            fresh = self.env.get_observations()
            for k in out:
                out[k][pending] = fresh[k][pending].cpu().numpy()
            reward[pending] = 0.0
            done[pending] = time_outs[pending] = False
        self._pending[:] = done
        return self._out(out), reward, done & ~time_outs, time_outs, info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """An RGB frame (H, W, 3) of env 0, following its torso (`render_mode="rgb_array"`)."""
        if self.render_mode is None:
            return None
        from astrostab.render import FrameMaker

        if self._renderer is None:
            self._renderer = FrameMaker(self.env, 640, 480, "follow", fast=True)
        return (self._renderer.render_world([], 0),)

    def close(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.env.close()
