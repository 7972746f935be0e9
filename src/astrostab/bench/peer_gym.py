"""Peer baseline: the stabilize task as most people would write it, beside astrostab at the same num_envs.

One `gymnasium.Env` per world, each with its own `mujoco.MjModel` / `MjData` compiled from the
exported MJCF, 10 substeps by `mujoco.mj_step(m, d, nstep=10)`, and per env in numpy: the MDP
state, the Table 1 actor (88) and critic (99) frames on 15 / 3-frame `deque` stacks, the ten
Table 2 reward terms (and astrostab's optional bracing term) plus the terminal rewards, the
Section 3.1 terminations with the dwell window, and contact-free resets (mj_forward +
resample). Thresholds and ranges are those of curriculum level 1 (they do not change the cost).
Vectorized by

  sync   gymnasium.vector.SyncVectorEnv over N envs (one process, one core);
  async  gymnasium.vector.AsyncVectorEnv over `workers` subprocesses (spawned, shared memory),
         each stepping N / workers envs in its own SyncVectorEnv (one process per env would
         mean hundreds of interpreters on a laptop, which nobody runs).

astrostab is measured through its Gymnasium interface (`astrostab.envs.gym.GymVectorEnv`,
numpy in / numpy out) with all cores. Random actions N(0, 0.3) clamped; best of `repeats`
alternating rounds.

    python -m astrostab.bench.peer_gym --envs 256
    astrostab bench --peer --peer-envs 256 ...   # the same rows in the bench JSON
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from astrostab.envs.config import EnvCfg
from astrostab.envs.curriculum import level_params
from astrostab.robot import CAPSULE_INTERIOR_M, export_xml, nominal_qpos, resolve_index
from astrostab.tasks import make_env

ACTION_STD = 0.3
BANK = 8
REASONS = ("diverged", "collision", "out_of_bounds", "overspeed", "orientation_deviation", "success", "time_out")


# ---------------------------------------------------------------------- numpy quaternion helpers (w, x, y, z)
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World-frame vector v expressed in the frame of orientation q."""
    w, u = q[0], -q[1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_to_euler_xyz(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (rad)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


# ---------------------------------------------------------------------- one world
class PeerStabilizeEnv(gym.Env):
    """One robot astronaut in one capsule: own MjModel/MjData, numpy MDP, deque frame stacks."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, xml_path: str, seed: int = 0, physics: str = "paper"):
        from astrostab.bench import apply_physics

        cfg = apply_physics(EnvCfg(), physics)
        self.model = mujoco.MjModel.from_xml_path(xml_path)
        self.model.opt.timestep = cfg.sim.timestep_s
        self.data = mujoco.MjData(self.model)
        self.idx = idx = resolve_index(self.model)
        self.substeps = cfg.sim.substeps
        self.dt = cfg.sim.timestep_s * cfg.sim.substeps
        self.lower, self.upper = idx.joint_lower, idx.joint_upper
        self.mid, self.half = 0.5 * (idx.joint_upper + idx.joint_lower), 0.5 * (idx.joint_upper - idx.joint_lower)
        self.nominal = nominal_qpos(self.model, idx)
        self.target = np.array([1.0, 0.0, 0.0, 0.0])  # a fixed upright target (task reorient)
        self.target_conj = self.target * np.array([1.0, -1.0, -1.0, -1.0])
        half = np.array(CAPSULE_INTERIOR_M) / 2
        self.bounds = (-half + cfg.terminations.bounds_margin_m, half - cfg.terminations.bounds_margin_m)
        self.level = level_params(cfg.curriculum, 1, cfg.terminations.ang_vel_min_radps)
        self.rand = cfg.randomization
        self.term = cfg.terminations
        rc = cfg.rewards
        s = self.dt if rc.scale_by_dt else 1.0
        self.rc = rc
        self.scales = {k: getattr(rc, k, 0.0) * s for k in (
            "lin_vel_exp", "ang_vel_exp", "orientation_exp", "joint_extension_exp", "dof_pos_limits",
            "action_smoothness", "limb_large_contact", "joint_torques", "joint_vel", "joint_acc",
            "limb_wall_contact")}  # the last one is astrostab's optional bracing term (0 in its presets)
        self.limb_wall = getattr(idx, "limb_wall", np.zeros(0, dtype=int))
        tr = cfg.terminal_rewards
        self.terminal = {r: getattr(tr, r) for r in REASONS}
        self.dwell = max(1, round(cfg.terminations.success_dwell_s / self.dt))
        self.n_actor, self.n_critic = cfg.observations.actor_frames, cfg.observations.critic_frames
        self.observation_space = gym.spaces.Dict({
            "actor": gym.spaces.Box(-np.inf, np.inf, (self.n_actor * 88,), np.float32),
            "critic": gym.spaces.Box(-np.inf, np.inf, (self.n_critic * 99,), np.float32),
        })
        self.action_space = gym.spaces.Box(-1.0, 1.0, (idx.nu,), np.float32)
        self._np_random, _ = gym.utils.seeding.np_random(seed)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """New contact-free random start; stacks hold zeros and the first frame."""
        super().reset(seed=seed)
        self._sample_start()
        nu = self.idx.nu
        self.actions, self.last, self.last_last = np.zeros(nu), np.zeros(nu), np.zeros(nu)
        self.steps = 0
        self.stable = 0
        self.ang_window = deque([0.0] * self.dwell, maxlen=self.dwell)
        self.joint_vel_prev = self.data.qvel[6:].copy()
        st = self._derive()
        actor, critic = self._frames(st)
        self.actor_stack = deque([np.zeros(88, np.float32)] * (self.n_actor - 1) + [actor], maxlen=self.n_actor)
        self.critic_stack = deque([np.zeros(99, np.float32)] * (self.n_critic - 1) + [critic], maxlen=self.n_critic)
        return self._obs(), {}

    def step(self, action):
        """One policy step of 10 physics steps; Table 2 reward, Section 3.1 terminations."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        self.last_last, self.last, self.actions = self.last, self.actions, a
        self.joint_vel_prev = self.data.qvel[6:].copy()
        self.data.ctrl[:] = self.half * a + self.mid  # eq. (4)
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)
        diverged = not (np.isfinite(self.data.qpos).all() and np.isfinite(self.data.qvel).all())
        st = self._derive()
        self.steps += 1
        reason = self._reason(st, diverged)
        reward = 0.0 if diverged else self._reward(st)
        if reason is not None:
            reward += self.terminal[reason]
        actor, critic = self._frames(st)
        self.actor_stack.append(actor)
        self.critic_stack.append(critic)
        terminated = reason is not None and reason != "time_out"
        truncated = reason == "time_out"
        return self._obs(), reward, terminated, truncated, {}

    # ------------------------------------------------------------------ MDP
    def _sample_start(self) -> None:
        rng, r, lv = self.np_random, self.rand, self.level
        d = self.data
        for attempt in range(r.max_resample + 2):
            qpos = self.nominal.copy()
            if attempt > r.max_resample:  # nominal fallback: upright, joints at nominal
                qpos[:3] = self._qpos[:3]
                qvel = self._qvel
            else:
                qpos[0] += rng.uniform(*r.base_pos_x_m)
                qpos[1:3] += rng.uniform(*r.base_pos_yz_m, size=2)
                axis = rng.integers(3)
                angle = rng.uniform(-1.0, 1.0) * math.radians(lv.euler_range_deg[axis])
                qpos[3:7] = 0.0
                qpos[3], qpos[4 + axis] = math.cos(angle / 2), math.sin(angle / 2)
                qpos[7:] = np.clip(qpos[7:] + rng.uniform(-r.joint_pos_rad, r.joint_pos_rad, self.idx.nu),
                                   self.lower, self.upper)
                qvel = np.zeros(self.model.nv)
                lin = np.array(lv.lin_vel_range_mps)
                qvel[0:3] = rng.uniform(-lin, lin)
                qvel[3:6] = rng.uniform(-r.ang_vel_radps, r.ang_vel_radps, 3)
            mujoco.mj_resetData(self.model, d)
            d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, self.mid
            mujoco.mj_forward(self.model, d)
            self._qpos, self._qvel = qpos, qvel
            if d.sensordata[self.idx.robot_wall] <= 0:
                return

    def _derive(self) -> dict[str, Any]:
        d, idx = self.data, self.idx
        qpos, qvel, sens = d.qpos, d.qvel, d.sensordata
        quat = qpos[3:7] / max(np.linalg.norm(qpos[3:7]), 1e-9)
        lin_vel = quat_rotate_inverse(quat, qvel[0:3])
        ang_vel = qvel[3:6].copy()
        dot = abs(float(np.dot(quat, self.target)))
        return {
            "pos": qpos[0:3].copy(),
            "quat": quat,
            "lin_vel": lin_vel,
            "ang_vel": ang_vel,
            "joint_pos": qpos[7:].copy(),
            "joint_vel": qvel[6:].copy(),
            "torque": sens[idx.torque],
            "limb_contact": (sens[idx.limb_found] > 0).astype(np.float64),
            "limb_force": np.linalg.norm(sens[idx.limb_force], axis=-1),
            "limb_wall": (sens[self.limb_wall] > 0).astype(np.float64),
            "collision": bool(sens[idx.head_wall] > 0 or sens[idx.torso_wall].max() > 0),
            "attitude_error": 2.0 * math.acos(min(dot, 1.0)),
            "lin_speed": float(np.linalg.norm(lin_vel)),
            "ang_speed": float(np.linalg.norm(ang_vel)),
        }

    def _reason(self, st: dict[str, Any], diverged: bool) -> str | None:
        lv, tc = self.level, self.term
        self.ang_window.append(st["ang_speed"])
        ang = float(np.mean(self.ang_window))  # ||w|| judged over the dwell window, as the env does
        calm = st["lin_speed"] <= lv.lin_vel_min_mps and st["attitude_error"] <= lv.attitude_min_rad
        self.stable = self.stable + 1 if calm else 0
        flags = (
            diverged,
            st["collision"],
            bool(((st["pos"] < self.bounds[0]) | (st["pos"] > self.bounds[1])).any()),
            st["lin_speed"] >= lv.lin_vel_max_mps or st["ang_speed"] >= tc.ang_vel_max_radps,
            st["attitude_error"] >= lv.attitude_max_rad,
            self.stable >= self.dwell and ang <= lv.ang_vel_min_radps,
            self.steps >= tc.episode_length_steps,
        )
        for name, hit in zip(REASONS, flags, strict=True):
            if hit:
                return name
        return None

    def _reward(self, st: dict[str, Any]) -> float:
        rc, sc, jp = self.rc, self.scales, st["joint_pos"]
        elbow, knee = np.linalg.norm(jp[self.idx.elbow_ids]), np.linalg.norm(jp[self.idx.knee_ids])
        terms = {
            "lin_vel_exp": math.exp(-rc.lin_vel_rate * st["lin_speed"]),
            "ang_vel_exp": math.exp(-rc.ang_vel_rate * st["ang_speed"]),
            "orientation_exp": math.exp(-rc.orientation_rate * st["attitude_error"]),
            "joint_extension_exp": math.exp(-elbow) + math.exp(-knee),
            "dof_pos_limits": float((np.maximum(jp - self.upper, 0) + np.maximum(self.lower - jp, 0)).sum()),
            "action_smoothness": float(np.linalg.norm(self.actions - 2.0 * self.last + self.last_last)),
            "limb_large_contact": float(np.clip(st["limb_force"] - rc.contact_force_threshold_n, 0.0,
                                                rc.contact_force_clip_n).sum()),
            "joint_torques": float(np.linalg.norm(st["torque"])),
            "joint_vel": float(np.linalg.norm(st["joint_vel"])),
            "joint_acc": float(np.square((st["joint_vel"] - self.joint_vel_prev) / self.dt).sum()),
            "limb_wall_contact": float(st["limb_wall"].sum()),
        }
        return sum(sc[k] * v for k, v in terms.items() if sc[k] != 0.0)

    def _frames(self, st: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """Table 1: actor frame (88) and critic frame (99), float32."""
        q = quat_mul(self.target_conj, st["quat"])
        if q[0] < 0:
            q = -q
        actor = np.concatenate([
            st["joint_pos"] - self.mid,
            st["joint_vel"],
            st["ang_vel"],
            quat_to_euler_xyz(st["quat"]),
            self.actions,
            q,
        ]).astype(np.float32)
        critic = np.concatenate([actor, st["lin_vel"], st["limb_contact"], self.target]).astype(np.float32)
        return actor, critic

    def _obs(self) -> dict[str, np.ndarray]:
        return {"actor": np.concatenate(self.actor_stack), "critic": np.concatenate(self.critic_stack)}


# ---------------------------------------------------------------------- vectorization
def make_sync(xml_path: str, num_envs: int, seed: int = 0, physics: str = "paper") -> gym.vector.SyncVectorEnv:
    """SyncVectorEnv of `num_envs` peer envs (one process)."""
    fns = [functools.partial(PeerStabilizeEnv, xml_path, seed + i, physics) for i in range(num_envs)]
    return gym.vector.SyncVectorEnv(fns)


class PeerChunk(gym.Env):
    """A SyncVectorEnv of k peer envs seen as one Env with batched spaces: the unit an async worker steps."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, xml_path: str, num_envs: int, seed: int = 0, physics: str = "paper"):
        self.vec = make_sync(xml_path, num_envs, seed, physics)
        self.observation_space = self.vec.observation_space
        self.action_space = self.vec.action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, _ = self.vec.reset(seed=seed)
        return obs, {}

    def step(self, action):
        # the inner SyncVectorEnv autoresets its envs; rewards and dones travel back in info
        obs, rew, term, trunc, _ = self.vec.step(action)
        return obs, float(rew.sum()), False, False, {"rewards": rew, "terminated": term, "truncated": trunc}

    def close(self, **kwargs):
        self.vec.close()


def make_async(
    xml_path: str, num_envs: int, workers: int = 2, seed: int = 0, physics: str = "paper"
) -> tuple[gym.vector.AsyncVectorEnv, bool]:
    """AsyncVectorEnv of `workers` spawned subprocesses of num_envs / workers envs; (env, shared_memory used)."""
    if num_envs % workers:
        raise ValueError(f"peer num_envs ({num_envs}) must be a multiple of the async workers ({workers})")
    k = num_envs // workers
    fns = [functools.partial(PeerChunk, xml_path, k, seed + j * k, physics) for j in range(workers)]
    try:
        return gym.vector.AsyncVectorEnv(fns, shared_memory=True, context="spawn"), True
    except Exception as e:  # shared memory unavailable (platform, space type): fall back to pipes
        print(f"peer: AsyncVectorEnv(shared_memory=True) failed ({e}); using pipes", file=sys.stderr)
        return gym.vector.AsyncVectorEnv(fns, shared_memory=False, context="spawn"), False


def check_equivalence(num_envs: int = 4, steps: int = 5, seed: int = 3) -> dict[str, float]:
    """Max |peer - astrostab| of the actor frame, critic frame and step reward for identical world states."""
    import torch

    from astrostab.tasks import cpu, make_env

    env = make_env("reorient", cfg=cpu().env, num_envs=num_envs, seed=seed)  # the peer holds upright
    gen = torch.Generator().manual_seed(seed)
    with torch.inference_mode():
        for _ in range(steps):
            env.step(torch.randn(num_envs, 26, generator=gen).mul_(ACTION_STD).clamp_(-1.0, 1.0))
    diff = {"actor_frame": 0.0, "critic_frame": 0.0, "reward": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        peer = PeerStabilizeEnv(str(export_xml(Path(tmp) / "astrostab_scene.xml")), seed=0)
        peer.reset()
        s = env.state
        for w in range(num_envs):
            state = env.sim.state[w]
            peer.data.qpos[:], peer.data.qvel[:] = state[env.index.qpos], state[env.index.qvel]
            peer.data.sensordata[:] = env.sim.sensor[w]
            peer.actions, peer.last, peer.last_last, peer.joint_vel_prev = (
                t[w].double().numpy() for t in (s.actions, s.last_actions, s.last_last_actions, s.joint_vel_prev)
            )
            st = peer._derive()
            actor, critic = peer._frames(st)
            diff["actor_frame"] = max(diff["actor_frame"], float(np.abs(actor - env._actor_frame[w].numpy()).max()))
            diff["critic_frame"] = max(diff["critic_frame"], float(np.abs(critic - env._critic_frame[w].numpy()).max()))
            if int(env.reason[w]) < 0:  # no terminal reward in this step: immediate terms only
                diff["reward"] = max(diff["reward"], abs(peer._reward(st) - float(env.rew_buf[w])))
    env.close()
    return diff


def _rate(num_envs: int, steps: int, step: Callable[[int], Any], warmup: int = 3) -> float:
    for i in range(warmup):
        step(i)
    t0 = time.perf_counter()
    for i in range(steps):
        step(i)
    return num_envs * steps / (time.perf_counter() - t0)


def run(
    envs: Sequence[int] = (256,),
    threads: int = 0,
    repeats: int = 3,
    steps: int = 0,
    workers: int = 2,
    seed: int = 0,
    xml_path: str | None = None,
    physics: str = "paper",
) -> dict[str, Any]:
    """Steps/s of astrostab (gym API), SyncVectorEnv and AsyncVectorEnv at each num_envs; ratios of astrostab."""
    from astrostab.bench import apply_physics
    from astrostab.envs.gym import GymVectorEnv
    from astrostab.tasks import cpu

    nthread = threads or os.cpu_count() or 1
    out: dict[str, Any] = {"threads": nthread, "workers": workers, "repeats": repeats, "physics": physics, "rows": []}
    with tempfile.TemporaryDirectory() as tmp:
        xml = xml_path or str(export_xml(Path(tmp) / "astrostab_scene.xml"))
        for n in envs:
            k = steps or max(20, 20_000 // n)
            rng = np.random.default_rng(seed)
            actions = np.clip(rng.normal(0.0, ACTION_STD, (BANK, n, 26)), -1.0, 1.0).astype(np.float32)
            cfg = apply_physics(cpu().env, physics)
            cfg.sim.num_threads = nthread
            ours = GymVectorEnv(make_env("reorient", cfg=cfg, num_envs=n, seed=seed), autoreset_mode="same_step")
            ours.reset(seed=seed)
            sync = make_sync(xml, n, seed, physics)
            sync.reset(seed=seed)
            asyn, shared = make_async(xml, n, workers, seed, physics)
            asyn.reset(seed=seed)
            chunk = actions.reshape(BANK, workers, n // workers, 26)
            best = {"astrostab": 0.0, "sync": 0.0, "async": 0.0}
            steppers = {
                "astrostab": lambda i, e=ours, a=actions: e.step(a[i % BANK]),
                "sync": lambda i, e=sync, a=actions: e.step(a[i % BANK]),
                "async": lambda i, e=asyn, a=chunk: e.step(a[i % BANK]),
            }
            try:
                for _ in range(repeats):
                    for name in ("astrostab", "sync", "astrostab", "async"):
                        best[name] = max(best[name], _rate(n, k, steppers[name]))
            finally:
                ours.close()
                sync.close()
                asyn.close()
            row = {
                "num_envs": n,
                "steps": k,
                "shared_memory": shared,
                "astrostab_sps": best["astrostab"],
                "sync_sps": best["sync"],
                "async_sps": best["async"],
                "astrostab_over_sync": best["astrostab"] / best["sync"],
                "astrostab_over_async": best["astrostab"] / best["async"],
            }
            out["rows"].append(row)
            print(
                f"peer  envs {n:5d}  astrostab {row['astrostab_sps']:9.0f}  sync {row['sync_sps']:9.0f}  "
                f"async({workers}) {row['async_sps']:9.0f} steps/s  astrostab/sync x{row['astrostab_over_sync']:.2f}"
                f"  astrostab/async x{row['astrostab_over_async']:.2f}",
                flush=True,
            )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m astrostab.bench.peer_gym --envs 256 [--json OUT]`."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, nargs="+", default=[256])
    p.add_argument("--threads", type=int, default=0, help="astrostab rollout threads (0: one per core)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--steps", type=int, default=0, help="policy steps per measurement (0: auto)")
    p.add_argument("--workers", type=int, default=2, help="AsyncVectorEnv subprocesses")
    p.add_argument("--json", metavar="OUT", default=None)
    p.add_argument("--check", action="store_true", help="only compare peer frames / rewards with astrostab's")
    args = p.parse_args(argv)
    if args.check:
        print("max |peer - astrostab| for identical world states:", check_equivalence())
        return 0
    res = run(args.envs, args.threads, args.repeats, args.steps, args.workers)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(res, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
