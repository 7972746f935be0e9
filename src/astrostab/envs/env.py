"""The robot astronaut's MDP as a batched environment on the generic core (`envs/core.py`, rsl_rl's VecEnv).

One `step()` in the core's fixed order (docs/architecture.md), filled in here:
  1. check actions (NaN/Inf fails loudly: they came from the policy), map to targets by eq. (4)
  2. physics: one rollout call of 10 substeps for all worlds; diverged worlds flagged
  3. derive the MDP state from qpos, qvel, sensordata
  4. terminations and success (eq. (1) held for the dwell window)
  5. rewards: Table 2 terms (dt-scaled) + the terminal reward of the episode's end reason
  6. bookkeeping of finished episodes, curriculum (Algorithm 1), auto-reset of finished envs
  7. observations: Table 1 frames pushed on the 15 / 3 frame stacks
"""

from __future__ import annotations

import functools
import math
from collections import deque

import numpy as np
import torch

from astrostab.config import ConfigError, validate
from astrostab.envs import actions as act
from astrostab.envs import rewards as rew
from astrostab.envs import terminations as term
from astrostab.envs.config import EnvCfg
from astrostab.envs.core import BatchedEnv
from astrostab.envs.curriculum import Curriculum, SuccessCohort
from astrostab.envs.domain import NEEDS_CONSTANTS, DomainRandomizer, world_field_names
from astrostab.envs.observations import actor_frame, critic_frame, frame_dims
from astrostab.envs.randomization import nominal_fallback, place_goals, sample_starts
from astrostab.envs.spec import MdpSpec
from astrostab.envs.state import SensorIndex, allocate, derive
from astrostab.robot import CAPSULE_INTERIOR_M, NUM_JOINTS, load_model, nominal_qpos, posture_targets, resolve_index
from astrostab.sim import make_sim

SUCCESS_WINDOW = 50
"""Paper Section 4: success rate over the last 50 completed episodes."""


def _all_finite(x: torch.Tensor) -> bool:
    """torch.isfinite(x).all(), in one reduction on the usual path: a NaN or Inf anywhere makes the sum
    non-finite; only when the sum is (overflow of huge finite values, or a real fault) is the exact test run."""
    return math.isfinite(float(x.sum())) or bool(torch.isfinite(x).all())


class AstroEnv(BatchedEnv):
    """N robot astronauts in N capsules running the MDP a task declares (`mdp`, envs/spec.py); observations are
    TensorDict groups `actor` and `critic`. Build one through a task: `astrostab.make_env("stabilize", ...)`."""

    def __init__(self, cfg: EnvCfg, num_envs: int, mdp: MdpSpec, seed: int = 0, device: str = "cpu"):
        validate(cfg)
        if not isinstance(mdp, MdpSpec):
            raise TypeError(f"mdp must be an MdpSpec (a task's declaration), got {type(mdp).__name__}")
        self.mdp = mdp
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ConfigError(f"num_envs must be an int >= 1, got {num_envs!r}")
        self.cfg = cfg
        world_fields = world_field_names(cfg.domain)
        if cfg.sim.backend != "rollout" and set(world_fields) & set(NEEDS_CONSTANTS):
            raise ConfigError(f"config key 'env.domain.mass_scale' or 'com_offset_m' randomizes mass per world, which "
                              f"env.sim.backend={cfg.sim.backend!r} does not yet do (MuJoCo's derived constants per "
                              "world); use rollout (friction, gains, torque limits, delay, noise, pushes run on both)")
        oc = cfg.observations
        if oc.goal != mdp.goal:
            raise ConfigError(f"config key 'env.observations.goal' is {oc.goal}, but this task's MDP "
                              f"{'has' if mdp.goal else 'has no'} goal")
        if mdp.goal and cfg.curriculum.goal_distance_max_m / 2 > cfg.goal.x_limit_m:
            raise ConfigError(f"config key 'env.curriculum.goal_distance_max_m' = {cfg.curriculum.goal_distance_max_m} "
                              f"does not fit within +-env.goal.x_limit_m = {cfg.goal.x_limit_m} of the centre")
        self.frame_dims = frame_dims(mdp.goal)  # (actor, critic) rows of one frame
        self._init_core(num_envs, device, {"actor": (oc.actor_frames, self.frame_dims[0]),
                                           "critic": (oc.critic_frames, self.frame_dims[1])})
        self.num_actions = NUM_JOINTS
        self.seed = seed
        self.model = load_model(timestep_s=cfg.sim.timestep_s, cone=cfg.sim.cone)
        self.index = resolve_index(self.model)
        self.sim = make_sim(cfg.sim, self.model, self.index, num_envs, device, world_fields=world_fields)
        self.dt = self.sim.dt
        self.max_episode_length = cfg.terminations.episode_length_steps
        self.generator = torch.Generator().manual_seed(seed)
        self._build_constants()
        self.state = allocate(num_envs, NUM_JOINTS, torch.tensor(mdp.target.quat_wxyz), device)
        self.curriculum = Curriculum(cfg.curriculum, self._curriculum_scales(), cfg.terminations.ang_vel_min_radps,
                                     goal=mdp.goal)
        self._build_buffers()
        self.domain = DomainRandomizer(cfg.domain, self.sim, self.model, int(self.model.jnt_bodyid[0]), num_envs,
                                       self.dt, seed, device)
        # the declared ends and the calm test read the buffers above: bound once, after them
        self._ends = [functools.partial(t.func, **t.params(self)) for t in self.mdp.terminations]
        self._calm = functools.partial(self.mdp.calm.func, **self.mdp.calm.params(self))
        self._target_from_start = mdp.target.mode == "start"  # read on every reset
        self._held_starts: tuple[torch.Tensor, torch.Tensor, np.ndarray] | None = None  # hold_starts()
        self.reset()
        self._sync_thresholds()
        if cfg.compile_mdp:
            try:
                self._compile_mdp()
            except Exception:
                self.close()  # the caller never gets this env: stop its rollout threads here
                raise

    # ------------------------------------------------------------------ construction
    def _build_constants(self) -> None:
        idx, dev = self.index, self.device
        self.joint_lower = torch.tensor(idx.joint_lower, dtype=torch.float32, device=dev)
        self.joint_upper = torch.tensor(idx.joint_upper, dtype=torch.float32, device=dev)
        self.joint_nominal = torch.tensor(idx.joint_mid, dtype=torch.float32, device=dev)
        center = posture_targets(idx, self.cfg.actions.residual_center)
        self.action_center = torch.tensor(center, dtype=torch.float32, device=dev)  # residual map centre
        self.nominal_qpos = torch.tensor(nominal_qpos(self.model, idx), dtype=torch.float64)
        self.sensor_index = SensorIndex.from_robot(idx, dev)
        half = torch.tensor(CAPSULE_INTERIOR_M, dtype=torch.float32, device=dev) / 2
        margin = self.cfg.terminations.bounds_margin_m
        self.bounds_lower, self.bounds_upper = -half + margin, half - margin
        self.dwell_steps = max(1, round(self.cfg.terminations.success_dwell_s / self.dt))
        rc = self.cfg.rewards
        dt_scale = self.dt if rc.scale_by_dt else 1.0
        self.reward_names = tuple(t.name for t in self.mdp.rewards)
        self.reward_scales = {t.name: getattr(rc, t.name) * dt_scale for t in self.mdp.rewards}
        self._build_thresholds()
        # terms with a zero scale are skipped on the step path
        self._terms = [
            (i, t.name, functools.partial(t.func, **t.params(self)), self.reward_scales[t.name])
            for i, t in enumerate(self.mdp.rewards)
            if self.reward_scales[t.name] != 0.0
        ]
        self._term_rows = torch.tensor([i for i, *_ in self._terms], dtype=torch.long, device=dev)
        self._term_scales = torch.tensor([sc for *_, sc in self._terms], device=dev).unsqueeze(-1)
        self._episode_reward_keys = [f"Episode_Reward/{name}" for name in (*self.reward_names, "terminal")]
        self._termination_keys = [f"Episode_Termination/{name}" for name in term.REASONS]
        self._success_reason = term.REASONS.index("success")
        # Algorithm 1's gate reads the episode means of the lin-vel and orientation rows
        gate = [self.reward_names.index("lin_vel_exp"), self.reward_names.index("orientation_exp")]
        self._gate_rows = torch.tensor(gate, device=dev)
        tr = self.cfg.terminal_rewards
        self.terminal_values = torch.tensor([getattr(tr, r) for r in term.REASONS], device=dev)
        unknown = [t.name for t in self.mdp.terminations if t.name not in term.REASONS]
        if unknown:
            raise ValueError(f"end terms {unknown} are not end reasons the env records ({term.REASONS})")
        # priority order of the flags (diverged first, then the declared ends), as indices into REASONS
        self._priority = torch.tensor([term.REASONS.index(r) for r in self.mdp.end_priority], device=dev)
        self._time_out_reason = term.REASONS.index(next(t.name for t in self.mdp.terminations if t.time_out))

    def _build_thresholds(self) -> None:
        """The level's Table 6 thresholds, each a 0-d float32 tensor that `_sync_thresholds` rewrites in place
        (what comparing with a Python float rounds to; a compiled step reads their current values)."""
        dev = self.device
        self.lin_vel_min = torch.zeros((), device=dev)
        self.attitude_min = torch.zeros((), device=dev)
        self.ang_vel_min = torch.zeros((), device=dev)
        self.lin_vel_max = torch.zeros((), device=dev)
        self.attitude_max = torch.zeros((), device=dev)

    def _curriculum_scales(self) -> tuple[float, float]:
        return (self.reward_scales["lin_vel_exp"], self.reward_scales["orientation_exp"])

    def _build_buffers(self) -> None:
        n, dev = self.num_envs, self.device
        self.actor_stack, self.critic_stack = self.stacks["actor"], self.stacks["critic"]
        self._actor_frame, self._critic_frame = self.frame_bufs["actor"], self.frame_bufs["critic"]
        self.rew_buf = torch.zeros(n, device=dev)
        self._term_values = torch.zeros(len(self._terms), n, device=dev)
        self._targets_buf = self.joint_nominal.expand(n, -1).clone()  # filtered targets (actions.target_filter)
        self.episode_sums = torch.zeros(len(self.reward_names) + 1, n, device=dev)  # Table 2 rows + terminal
        self.stable_steps = torch.zeros(n, dtype=torch.long, device=dev)
        self.start_quat = torch.zeros(n, 4, device=dev)  # each episode's start attitude (a teacher reads it)
        self._ang_window = torch.zeros(n, self.dwell_steps, device=dev)  # ||w|| over the dwell window
        self.reason = torch.zeros(n, dtype=torch.long, device=dev)  # index into REASONS, valid where done
        self.success_history: deque[bool] = deque(maxlen=SUCCESS_WINDOW)
        self.cohort = SuccessCohort(n, dev)  # what the curriculum's success gate reads (not the last 50)
        self.termination_counts = dict.fromkeys(term.REASONS, 0)
        self._slot = torch.zeros(1, dtype=torch.long, device=dev)  # the dwell window's column of this step
        self._thresholds_of = None  # the level params the thresholds were last written from
        self._fused: dict = {}  # compiled step parts (env.compile_mdp)
        # the step's parts, bound once: eager methods, or their compiled versions (`_compile_mdp`)
        self._step_derive, self._step_evaluate, self._step_frames = self._derive_all, self._evaluate, self._frames

    # ------------------------------------------------------------------ the core's hooks (env/core.py)
    def _on_full_reset(self) -> None:
        self.cohort.restart()  # abandoned episodes must not count for the success gate

    def _act(self, actions: torch.Tensor) -> torch.Tensor:
        """Check and clip the actions, map them to joint targets, step the backend: diverged (N,)."""
        self._check_actions(actions)
        s = self.state
        s.last_last_actions.copy_(s.last_actions)
        s.last_actions.copy_(s.actions)
        torch.clamp(actions.to(self.device), -1.0, 1.0, out=s.actions)
        s.joint_vel_prev.copy_(s.joint_vel)
        targets = self.domain.delay(self._targets(s.actions))
        self.domain.push(self.episode_length_buf, self.sim.qvel)
        return self.sim.step(targets).to(self.device)

    def _post_physics(self, diverged: torch.Tensor) -> None:
        """The MDP state of every env; a diverged world's is zeroed."""
        if self._fused:  # once per step: every compiled part reads the same tensors
            self._fused["derive"].check_bindings()
        self._step_derive()
        if bool(diverged.any()):
            self.state.sanitize_(diverged)

    def _evaluate_step(self) -> tuple[torch.Tensor, torch.Tensor]:
        self._slot.fill_(self.common_step_counter % self.dwell_steps)
        self._sync_thresholds()
        return self._step_evaluate()

    def _derive_reset(self, ids: torch.Tensor) -> None:
        """The MDP state of freshly reset envs `ids` (all rows at once where the step is compiled)."""
        if self._fused and ids.numel() < self.num_envs:  # a fused call beats an eager gather of the reset rows
            self._step_derive()
        else:
            derive(self.state, self.sim.qpos, self.sim.qvel, self.sim.sensordata, self.sensor_index, ids,
                   goal=self.mdp.goal)

    def _after_step(self, log: dict) -> None:
        if self.success_history:
            log["Metrics/success_rate_50"] = self.success_rate
        if self.curriculum.maybe_advance(self.cohort.rate):
            log["Curriculum/advanced"] = 1.0
            self.cohort.restart()

    # ------------------------------------------------------------------ step parts
    def _derive_all(self) -> None:
        derive(self.state, self.sim.qpos, self.sim.qvel, self.sim.sensordata, self.sensor_index, goal=self.mdp.goal)

    def _evaluate(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Count the step, resolve terminations, add up rewards: time_outs and dones (N,)."""
        diverged = self.sim.diverged.to(self.device)
        self.episode_length_buf.add_(1)
        terminated, time_outs = self._terminations(diverged)
        self._rewards(diverged)
        return time_outs, terminated | time_outs

    def _compile_mdp(self) -> None:
        """Trace and compile the step parts (env.compile_mdp): 15-30 s on 2 cores, less once cached by inductor."""
        from astrostab.envs.fused import CompiledPart

        try:
            self._fused = {
                "derive": CompiledPart(self, self._derive_all, "derive"),
                "evaluate": CompiledPart(self, self._evaluate, "evaluate"),
                "frames": CompiledPart(self, self._frames, "frames"),
            }
            self._step_derive, self._step_evaluate, self._step_frames = (
                self._fused["derive"], self._fused["evaluate"], self._fused["frames"]
            )
        except Exception as err:  # no C++ compiler, an unsupported op: say which key to turn off
            raise RuntimeError(
                f"env.compile_mdp=true: TorchInductor could not compile the MDP ({type(err).__name__}: "
                f"{str(err).splitlines()[0] if str(err) else ''}); set env.compile_mdp=false"
            ) from err

    def _sync_thresholds(self) -> None:
        """Write the level's Table 6 thresholds into their tensors when the level changed."""
        p = self.curriculum.params
        if p is not self._thresholds_of:
            values = (p.lin_vel_min_mps, p.attitude_min_rad, p.ang_vel_min_radps, p.lin_vel_max_mps, p.attitude_max_rad)
            for t, v in zip(self.thresholds, values, strict=True):
                t.copy_(torch.tensor(v))
            self._thresholds_of = p

    @property
    def thresholds(self) -> tuple[torch.Tensor, ...]:
        """(v_min, dtheta_min, w_min, v_max, dtheta_max) of this level, 0-d tensors (m/s, rad, rad/s)."""
        return (self.lin_vel_min, self.attitude_min, self.ang_vel_min, self.lin_vel_max, self.attitude_max)

    def _check_actions(self, actions: torch.Tensor) -> None:
        if actions.shape != (self.num_envs, self.num_actions):
            expected = (self.num_envs, self.num_actions)
            raise ValueError(f"actions from the policy must have shape {expected}, got {tuple(actions.shape)}")
        if _all_finite(actions):
            return
        finite = torch.isfinite(actions).all(dim=-1)
        if not bool(finite.all()):
            bad = (~finite).nonzero().squeeze(-1)[:8].tolist()
            raise ValueError(
                f"actions from the policy contain NaN or Inf (envs {bad}); nothing was sent to MuJoCo"
            )

    def _check_outputs(self) -> None:
        """Rewards and the newest frames must be finite (older frames were checked when they were new)."""
        if not _all_finite(self.rew_buf):
            raise FloatingPointError("reward is NaN or Inf: a reward term produced a non-finite value")
        if not _all_finite(self._critic_frame):
            raise FloatingPointError("observation is NaN or Inf: an observation term produced a non-finite value")

    def _targets(self, a: torch.Tensor) -> torch.Tensor:
        ac = self.cfg.actions
        if ac.mode == "absolute":
            new = act.absolute_targets(a, self.joint_lower, self.joint_upper)
        else:
            new = act.residual_targets(a, self.action_center, ac.residual_scale_rad, self.joint_lower, self.joint_upper)
        if ac.target_filter > 0.0:
            self._targets_buf.mul_(ac.target_filter).add_(new, alpha=1.0 - ac.target_filter)
            return self._targets_buf
        return new

    def _terminations(self, diverged: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Resolve each env's end reason in the declared priority (a failure in the same step beats success)."""
        s = self.state
        # the dwell bookkeeping of eq. (1): ||w|| over the window, and the count of consecutive calm steps
        self._ang_window.index_copy_(1, self._slot, s.ang_speed.unsqueeze(1))
        self.stable_steps.add_(1).mul_(self._calm(s))
        flags = torch.stack([diverged, *(end(s) for end in self._ends)], dim=-1)
        # (N, 1 + ends): env-major, so the reductions below run over contiguous rows
        first = torch.argmax(flags.view(torch.uint8), dim=-1)
        any_flag = flags.any(dim=-1)
        self.reason.copy_(torch.where(any_flag, self._priority[first], -1))
        time_outs = self.reason == self._time_out_reason
        terminated = any_flag & ~time_outs
        return terminated, time_outs

    def _rewards(self, diverged: torch.Tensor) -> None:
        """r_t = sum_i mu_i r_i (Table 2) + the terminal reward of the end reason (Section 4)."""
        values = self._term_values  # (T, N): one row per active term
        for row, (_, _, fn, _) in enumerate(self._terms):
            values[row] = fn(self.state)
        values.mul_(self._term_scales)
        values.mul_(~diverged)  # a diverged world's zeroed state must not earn (or log) reward
        self.episode_sums.index_add_(0, self._term_rows, values)
        torch.sum(values, dim=0, out=self.rew_buf)
        ended = self.reason >= 0
        terminal = torch.where(ended, self.terminal_values[self.reason.clamp_min(0)], 0.0)
        self.rew_buf += terminal
        self.episode_sums[-1] += terminal

    def _frames(self) -> None:
        """This step's Table 1 frames for every env, into `_actor_frame` and `_critic_frame`."""
        actor_frame(self.state, self._actor_frame, self.joint_nominal)
        critic_frame(self.state, self._actor_frame, self._critic_frame)

    def _corrupt_frames(self) -> None:
        """The actor's observation noise (env.domain), after the critic has copied the clean frame."""
        if self.domain.noise:
            self.domain.corrupt(self._actor_frame)

    def _final_observations(self, ids: torch.Tensor) -> dict:
        """The last observation and base state of the envs `ids` that just ended, before their reset."""
        actor_frame(self.state, self._actor_frame, self.joint_nominal)
        critic_frame(self.state, self._actor_frame, self._critic_frame)
        a_dim, c_dim = self.frame_dims
        actor = torch.cat([self.actor_stack.current[ids, a_dim:], self._actor_frame[ids]], dim=-1)
        critic = torch.cat([self.critic_stack.current[ids, c_dim:], self._critic_frame[ids]], dim=-1)
        s = self.state
        names = ("base_pos", "base_quat", "base_lin_vel", "base_ang_vel", "joint_pos")
        if self.mdp.goal:
            names = (*names, "goal_pos")
        return {
            "final_obs": {"actor": actor, "critic": critic},
            "final_state": {name: getattr(s, name)[ids].clone() for name in names},
        }

    # ------------------------------------------------------------------ episodes and resets
    def _finish_episodes(self, ids: torch.Tensor) -> dict:
        """Per-term episode sums, end reasons, success-rate window and curriculum statistics."""
        sums = self.episode_sums[:, ids]  # (terms + 1, k): one gather for every row
        log: dict = dict(zip(self._episode_reward_keys, sums.unbind(0), strict=True))
        reasons = self.reason[ids]
        hits = torch.nn.functional.one_hot(reasons, len(term.REASONS))  # (k, reasons)
        log.update(zip(self._termination_keys, hits.T.float().unbind(0), strict=True))
        for name, n in zip(term.REASONS, hits.sum(dim=0).tolist(), strict=True):
            self.termination_counts[name] += n
        success = hits[:, self._success_reason].bool()
        self.success_history.extend(success.tolist())
        cohort_rate = self.cohort.ended(ids, success)
        if cohort_rate is not None:
            log["Curriculum/cohort_success_rate"] = cohort_rate
        length = self.episode_length_buf[ids].clamp_min(1).to(torch.float32)
        self.curriculum.record((sums[self._gate_rows] / length).T.cpu().numpy())
        return log

    def _reset_envs(self, ids: torch.Tensor) -> None:
        """New random starts for `ids`, resampled until none touches the capsule (Section 3.1)."""
        ids_np = ids.cpu().numpy()
        if self._held_starts is not None:  # a planner's given starts, one per env
            q, v, sn = self._held_starts
            qpos, qvel, sens = q[ids_np], v[ids_np], sn[ids_np]
        else:
            qpos, qvel, sens, goal = self._sample_contact_free(len(ids_np))
        self.sim.set_state(ids_np, qpos.numpy(), qvel.numpy(), sens)
        self.cohort.started(ids)
        s = self.state
        if self.mdp.goal:
            s.goal_pos[ids] = goal.to(self.device, torch.float32)
        quat = qpos[:, 3:7].to(self.device, torch.float32)  # the sampler's starts are on the CPU
        self.start_quat[ids] = quat / torch.linalg.vector_norm(quat, dim=-1, keepdim=True)
        if self._target_from_start:  # hold the attitude the episode starts in
            s.target_quat[ids] = self.start_quat[ids]
        for t in (s.actions, s.last_actions, s.last_last_actions):
            t[ids] = 0.0
        s.joint_vel_prev[ids] = torch.as_tensor(qvel[:, 6:], dtype=torch.float32, device=self.device)
        self._targets_buf[ids] = self.joint_nominal
        self.domain.reset(ids, self.joint_nominal)
        self.episode_length_buf[ids] = 0
        self.episode_sums[:, ids] = 0.0
        self.stable_steps[ids] = 0
        self._ang_window[ids] = 0.0

    def hold_starts(self, qpos: torch.Tensor | None, qvel: torch.Tensor | None = None) -> None:
        """Make every later reset of env i start from (qpos[i], qvel[i]) instead of a random draw, so that a
        planner can hold candidates on given starts (None: draw again). Float64 CPU tensors (num_envs, nq/nv)."""
        if qpos is None:
            self._held_starts = None
            return
        if self.mdp.goal:
            raise ValueError("hold_starts: a task with a goal draws each goal with its start; held starts have none")
        if qpos.shape != (self.num_envs, self.index.nq) or qvel is None or qvel.shape != (self.num_envs, self.index.nv):
            raise ValueError(f"hold_starts: need qpos ({self.num_envs}, {self.index.nq}) and qvel "
                             f"({self.num_envs}, {self.index.nv}), got {tuple(qpos.shape)} and "
                             f"{None if qvel is None else tuple(qvel.shape)}")
        q, v = qpos.to(torch.float64).clone(), qvel.to(torch.float64).clone()
        self._held_starts = (q, v, self._probe(q, v))

    def hold_starts_at(self, ids: torch.Tensor, qpos: torch.Tensor, qvel: torch.Tensor) -> None:
        """Change the held starts of envs `ids` alone (k,), to (k, nq) / (k, nv): a planner streaming starts
        through the envs gives a world its next start without probing every world's."""
        if self._held_starts is None:
            raise ValueError("hold_starts_at: no held starts to change; call hold_starts first")
        q, v, sn = self._held_starts
        ids_np = ids.cpu().numpy()
        qq, vv = qpos.to(torch.float64), qvel.to(torch.float64)
        q[ids_np], v[ids_np] = qq, vv
        sn[ids_np] = self._probe(qq, vv)

    def _sample_contact_free(self, k: int) -> tuple[torch.Tensor, torch.Tensor, np.ndarray, torch.Tensor | None]:
        """Sample k starts; also return the sensors at the accepted starts (k, nsensordata) and, for a task with
        a goal, each start's goal point (k, 3), world frame."""
        rc = self.cfg.randomization
        qpos, qvel, _ = sample_starts(
            self.generator, k, self.nominal_qpos, self.joint_lower, self.joint_upper, rc, self.curriculum.params
        )
        goal = self._place_goals(qpos)
        for attempt in range(rc.max_resample + 2):
            sens = self._probe(qpos, qvel)
            touching = torch.from_numpy(sens[:, self.index.robot_wall] > 0)
            if not bool(touching.any()):
                break
            bad = touching.nonzero().squeeze(-1)
            if attempt >= rc.max_resample:
                qpos[bad] = nominal_fallback(qpos[bad], self.nominal_qpos)
                continue
            new_qpos, new_qvel, _ = sample_starts(
                self.generator, len(bad), self.nominal_qpos, self.joint_lower, self.joint_upper, rc,
                self.curriculum.params,
            )
            new_goal = self._place_goals(new_qpos)
            qpos[bad], qvel[bad] = new_qpos, new_qvel
            if goal is not None:
                goal[bad] = new_goal
        return qpos, qvel, sens, goal

    def _place_goals(self, qpos: torch.Tensor) -> torch.Tensor | None:
        """For a task with a goal: move the starts along x for the level's goal distance, return the goals."""
        if not self.mdp.goal:
            return None
        return place_goals(self.generator, qpos, self.nominal_qpos, self.curriculum.params.goal_distance_m,
                           self.cfg.goal.x_limit_m, self.cfg.randomization.base_pos_x_m)

    def _probe(self, qpos: torch.Tensor, qvel: torch.Tensor) -> np.ndarray:
        states = np.zeros((qpos.shape[0], self.index.nstate))
        states[:, self.index.qpos] = qpos.numpy()
        states[:, self.index.qvel] = qvel.numpy()
        return self.sim.probe_sensors(states)

    # ------------------------------------------------------------------ logging and state
    def _log_step(self) -> dict:
        p = self.curriculum.params
        log = {
            "Curriculum/level": float(self.curriculum.level),
            "Curriculum/lin_vel_min_mps": p.lin_vel_min_mps,
            "Curriculum/attitude_min_deg": p.attitude_min_deg,
            "Curriculum/lin_vel_range_y_mps": p.lin_vel_range_mps[1],
            "Curriculum/euler_range_deg": p.euler_range_deg[0],
            "Curriculum/ang_vel_min_radps": p.ang_vel_min_radps,
        }
        return log

    @property
    def success_rate(self) -> float:
        """Fraction of the last 50 completed episodes that ended in success (the paper's metric).

        Read every step: a Python sum over the 50 bools, where np.mean first converts the deque (~25 us).
        """
        history = self.success_history
        return sum(history) / len(history) if history else math.nan

    def state_dict(self) -> dict:
        """Everything needed to continue bit-for-bit: worlds, histories, stacks, curriculum, RNG."""
        st = self.state
        return {
            "curriculum": self.curriculum.state_dict(),
            "cohort": self.cohort.state_dict(),
            "success_history": list(self.success_history),
            "termination_counts": dict(self.termination_counts),
            "generator": self.generator.get_state(),
            **self.sim.state_dict(),
            **self._core_state_dict(),
            "history": torch.stack([st.actions, st.last_actions, st.last_last_actions, st.joint_vel_prev]).clone(),
            "stable_steps": self.stable_steps.clone(),
            "ang_window": self._ang_window.clone(),
            "episode_sums": self.episode_sums.clone(),
            "episode_sum_terms": list(self.reward_names),
            "targets": self._targets_buf.clone(),
            "target_quat": self.state.target_quat.clone(),
            "goal_pos": self.state.goal_pos.clone(),
            **self.domain.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore `state_dict()`; the env must have the same number of envs and config."""
        self.sim.load_state_dict(state)  # first: a state of another world count or model fails before any change
        self.curriculum.load_state_dict(state["curriculum"])
        if "cohort" in state:  # absent in checkpoints of older runs: the next episodes open a new cohort
            self.cohort.load_state_dict(state["cohort"])
        else:
            self.cohort.restart()
        self.success_history = deque(state["success_history"], maxlen=SUCCESS_WINDOW)
        self.termination_counts = dict(state["termination_counts"])
        self.generator.set_state(state["generator"])
        self._load_core_state_dict(state)
        st = self.state
        for t, v in zip((st.actions, st.last_actions, st.last_last_actions, st.joint_vel_prev), state["history"],
                        strict=True):
            t.copy_(v)
        self.stable_steps.copy_(state["stable_steps"])
        self._ang_window.copy_(state["ang_window"])
        self._load_episode_sums(state)
        self._targets_buf.copy_(state["targets"])
        if "target_quat" in state:  # absent in checkpoints of older runs, whose target was the fixed one
            st.target_quat.copy_(state["target_quat"])
        if "goal_pos" in state:  # absent in checkpoints of runs before goals
            st.goal_pos.copy_(state["goal_pos"])
        self.domain.load_state_dict(state)
        derive(st, self.sim.qpos, self.sim.qvel, self.sim.sensordata, self.sensor_index, goal=self.mdp.goal)

    def _load_episode_sums(self, state: dict) -> None:
        """Episode sums by term name: rows of terms added since are 0, rows of retired terms are dropped."""
        sums = state["episode_sums"]
        names = state.get("episode_sum_terms") or rew.SAVED_TERMS_BEFORE_NAMES[: sums.shape[0] - 1]
        self.episode_sums.zero_()
        for row, name in enumerate(names):
            if name in self.reward_names:
                self.episode_sums[self.reward_names.index(name)] = sums[row]
        self.episode_sums[-1] = sums[-1]  # the terminal row stays last

    def close(self) -> None:
        self.sim.close()
