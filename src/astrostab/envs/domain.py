"""Domain randomization (ours, `env.domain`): model error per world, drawn at each reset from the defaults.

Three kinds, each off at its neutral value so that a run without it is bit for bit the run before it:
  - model fields (mass and inertia, the torso's centre of mass, friction, kp, kd, torque limit): one scale per
    world and field group, written into that world's own copy of the model (`sim.set_world_fields`) as
    default x scale, so a second reset never compounds a first;
  - an action delay of k policy steps per world (a ring of the last targets);
  - actor observation noise per Table 1 component, and one velocity kick to the base per episode.
The draws come from the randomizer's own generator, so turning one on leaves the episode starts unchanged.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from astrostab.envs.config import DomainCfg

FIELD_SCALES = {
    "mass_scale": ("body_mass", "body_inertia"),
    "friction_scale": ("geom_friction",),
    "kp_scale": ("actuator_gainprm", "actuator_biasprm"),
    "kd_scale": ("actuator_gainprm", "actuator_biasprm"),  # written together with kp's
    "torque_limit_scale": ("actuator_forcerange",),
}
"""Config range -> the MjModel fields its one draw per world scales (the torso's `body_ipos`: `com_offset_m`)."""

NEEDS_CONSTANTS = ("body_mass", "body_inertia", "body_ipos")
"""Fields after whose change MuJoCo's derived constants (subtree masses, inverse weights) are recomputed."""

NOISE_SLICES = {  # actor frame columns (envs/observations.actor_frame) of each noisy Table 1 component
    "noise_joint_pos_rad": slice(0, 26),
    "noise_joint_vel_radps": slice(26, 52),
    "noise_ang_vel_radps": slice(52, 55),
    "noise_euler_rad": slice(55, 58),
    "noise_q_diff": slice(84, 88),
}


def _width(r: tuple[float, float]) -> bool:
    """A range that changes something: not the neutral (1, 1)."""
    return tuple(r) != (1.0, 1.0)


def world_field_names(cfg: DomainCfg) -> tuple[str, ...]:
    """The MjModel fields `cfg` gives each world its own values of (what `DomainRandomizer.world_fields` writes)."""
    names = [f for key, fields in FIELD_SCALES.items() if _width(getattr(cfg, key)) for f in fields]
    if cfg.com_offset_m > 0.0:
        names.append("body_ipos")
    return tuple(dict.fromkeys(names))


class DomainRandomizer:
    """What `env.domain` turns on, for N worlds of one sim backend; every method is a no-op for what is off."""

    def __init__(self, cfg: DomainCfg, sim, model: mujoco.MjModel, torso_body: int, num_envs: int, dt: float,
                 seed: int, device: str):
        self.cfg, self.sim, self.num_envs, self.dt, self.device = cfg, sim, num_envs, dt, device
        self.generator = torch.Generator().manual_seed(seed * 7919 + 104_729)
        self.scaled = [k for k in FIELD_SCALES if _width(getattr(cfg, k))]
        self.com = cfg.com_offset_m > 0.0
        self.torso_body = torso_body
        self.defaults = {
            "body_mass": model.body_mass.copy(), "body_inertia": model.body_inertia.copy(),
            "body_ipos": model.body_ipos.copy(), "geom_friction": model.geom_friction.copy(),
            "actuator_gainprm": model.actuator_gainprm.copy(), "actuator_biasprm": model.actuator_biasprm.copy(),
            "actuator_forcerange": model.actuator_forcerange.copy(),
        }
        self.scales = torch.ones(num_envs, len(FIELD_SCALES), dtype=torch.float64)  # per world, FIELD_SCALES order
        self.com_offsets = torch.zeros(num_envs, 3, dtype=torch.float64)
        hi = cfg.action_delay_steps[1]
        self.max_delay = hi
        self.delays = torch.zeros(num_envs, dtype=torch.long, device=device)
        self._ring = None if hi == 0 else torch.zeros(hi + 1, num_envs, model.nu, device=device)
        self._slot = 0
        self._rows = torch.arange(num_envs, device=device)
        self._flat_idx = torch.zeros(num_envs, dtype=torch.long, device=device)  # row of each world's target
        self._delayed = torch.zeros(num_envs, model.nu, device=device)
        self.noise = [(NOISE_SLICES[k], getattr(cfg, k)) for k in NOISE_SLICES if getattr(cfg, k) > 0.0]
        width = max((s.stop - s.start for s, _ in self.noise), default=0)
        self._noise_buf = torch.empty(num_envs, width, device=device)
        self.pushes = cfg.push_mps[1] > 0.0
        self.push_step = torch.full((num_envs,), -1, dtype=torch.long, device=device)
        self.push_vel = torch.zeros(num_envs, 3, dtype=torch.float64, device=device)
        self._hit = torch.zeros(num_envs, dtype=torch.bool, device=device)

    @property
    def model_fields(self) -> bool:
        """Whether any model field is drawn per world (these need a backend with per-world models)."""
        return bool(self.scaled) or self.com

    # ------------------------------------------------------------------ at reset
    def reset(self, ids: torch.Tensor, start_targets: torch.Tensor) -> None:
        """New draws for the worlds `ids` starting an episode whose first targets are `start_targets` (k, nu)."""
        k, gen = len(ids), self.generator
        if self.model_fields:
            ids_cpu = ids.cpu()
            for col, key in enumerate(FIELD_SCALES):
                if key in self.scaled:
                    lo, hi = getattr(self.cfg, key)
                    self.scales[ids_cpu, col] = torch.rand(k, generator=gen, dtype=torch.float64) * (hi - lo) + lo
            if self.com:
                x = self.cfg.com_offset_m
                self.com_offsets[ids_cpu] = (torch.rand(k, 3, generator=gen, dtype=torch.float64) * 2 - 1) * x
            self._write_fields(ids_cpu)
        if self._ring is not None:
            lo, hi = self.cfg.action_delay_steps
            self.delays[ids] = torch.randint(lo, hi + 1, (k,), generator=gen).to(self.device)
            self._ring[:, ids] = start_targets
        if self.pushes:
            lo, hi = self.cfg.push_window_s
            t = torch.rand(k, generator=gen, dtype=torch.float64) * (hi - lo) + lo
            self.push_step[ids] = torch.round(t / self.dt).long().clamp_min(1).to(self.device)
            size_lo, size_hi = self.cfg.push_mps
            size = torch.rand(k, 1, generator=gen, dtype=torch.float64) * (size_hi - size_lo) + size_lo
            direction = torch.randn(k, 3, generator=gen, dtype=torch.float64)
            direction /= torch.linalg.vector_norm(direction, dim=1, keepdim=True).clamp_min(1e-12)
            self.push_vel[ids] = (size * direction).to(self.device)

    def world_fields(self, ids: torch.Tensor) -> dict[str, np.ndarray]:
        """The model fields of worlds `ids` (k, ...) under their current draws, each from the defaults."""
        d, s = self.defaults, self.scales[ids].numpy()
        col = {key: s[:, i] for i, key in enumerate(FIELD_SCALES)}
        out = {}
        if "mass_scale" in self.scaled:
            out["body_mass"] = d["body_mass"][None] * col["mass_scale"][:, None]
            out["body_inertia"] = d["body_inertia"][None] * col["mass_scale"][:, None, None]
        if self.com:
            ipos = np.repeat(d["body_ipos"][None], len(ids), axis=0)
            ipos[:, self.torso_body] += self.com_offsets[ids].numpy()
            out["body_ipos"] = ipos
        if "friction_scale" in self.scaled:
            fr = np.repeat(d["geom_friction"][None], len(ids), axis=0)
            fr[:, :, 0] *= col["friction_scale"][:, None]
            out["geom_friction"] = fr
        if "kp_scale" in self.scaled or "kd_scale" in self.scaled:  # position actuator: gain kp, bias (0, -kp, -kd)
            kp, kd = col["kp_scale"][:, None], col["kd_scale"][:, None]
            gain = np.repeat(d["actuator_gainprm"][None], len(ids), axis=0)
            bias = np.repeat(d["actuator_biasprm"][None], len(ids), axis=0)
            gain[:, :, 0] *= kp
            bias[:, :, 1] *= kp
            bias[:, :, 2] *= kd
            out["actuator_gainprm"], out["actuator_biasprm"] = gain, bias
        if "torque_limit_scale" in self.scaled:
            out["actuator_forcerange"] = d["actuator_forcerange"][None] * col["torque_limit_scale"][:, None, None]
        return out

    def _write_fields(self, ids: torch.Tensor) -> None:
        fields = self.world_fields(ids)
        recompute = any(f in fields for f in NEEDS_CONSTANTS)
        self.sim.set_world_fields(ids.numpy(), fields, recompute_constants=recompute)

    # ------------------------------------------------------------------ every step
    def delay(self, targets: torch.Tensor) -> torch.Tensor:
        """The targets each world receives this step: its own, `delays[i]` policy steps old."""
        if self._ring is None:
            return targets
        n, worlds = self.max_delay + 1, self.num_envs
        self._slot = (self._slot + 1) % n
        self._ring[self._slot] = targets
        idx = torch.sub(self._slot + n, self.delays, out=self._flat_idx).remainder_(n).mul_(worlds).add_(self._rows)
        return torch.index_select(self._ring.view(n * worlds, -1), 0, idx, out=self._delayed)

    def push(self, episode_length: torch.Tensor, qvel: torch.Tensor) -> None:
        """Kick the base of every world whose episode reaches its push step now (before the physics step)."""
        if not self.pushes:
            return
        torch.eq(episode_length, self.push_step, out=self._hit)
        if bool(self._hit.any()):
            qvel[self._hit.to(qvel.device), 0:3] += self.push_vel[self._hit].to(qvel.device, qvel.dtype)

    def corrupt(self, actor_frame: torch.Tensor) -> None:
        """U[-x, x] noise on the actor frame's noisy components, in place."""
        for sl, x in self.noise:
            buf = self._noise_buf[:, : sl.stop - sl.start]
            torch.rand(buf.shape, generator=self.generator, out=buf)
            actor_frame[:, sl].add_(buf.mul_(2.0 * x).sub_(x))

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        """The draws and the delay ring, so that a resumed run continues bit for bit."""
        out = {"domain_generator": self.generator.get_state(), "domain_scales": self.scales.clone(),
               "domain_com": self.com_offsets.clone(), "domain_delays": self.delays.clone(),
               "domain_push_step": self.push_step.clone(), "domain_push_vel": self.push_vel.clone(),
               "domain_slot": self._slot}
        if self._ring is not None:
            out["domain_ring"] = self._ring.clone()
        return out

    def load_state_dict(self, state: dict) -> None:
        if "domain_scales" not in state:
            return  # saved before domain randomization: every draw is neutral
        self.generator.set_state(state["domain_generator"])
        self.scales.copy_(state["domain_scales"])
        self.com_offsets.copy_(state["domain_com"])
        self.delays.copy_(state["domain_delays"])
        self.push_step.copy_(state["domain_push_step"])
        self.push_vel.copy_(state["domain_push_vel"])
        self._slot = int(state["domain_slot"])
        if self._ring is not None and "domain_ring" in state and state["domain_ring"].shape == self._ring.shape:
            self._ring.copy_(state["domain_ring"])
        if self.model_fields:
            self._write_fields(torch.arange(self.num_envs))

