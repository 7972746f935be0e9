"""Backend `warp`: N worlds of the same model on MuJoCo Warp (`mujoco_warp`), on a CUDA GPU or Warp's CPU device.

One `step()` writes the joint targets into `ctrl` and runs `substeps` physics steps; on CUDA these are
captured once into a CUDA graph and replayed. `qpos`, `qvel` and `sensordata` are zero-copy torch views of
the Warp arrays (`wp.to_torch`) on the env's device, in float32 (MuJoCo Warp computes in float32; the
`rollout` backend in float64). What differs from native MuJoCo is in docs/architecture.md ("Backends").

Divergence: MuJoCo Warp raises no per-world warning, so a world whose state is no longer finite after the
step is `diverged`; the env then ends its episode and `set_state` replaces it.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch

from astrostab.robot import RobotIndex

WORLD_FIELDS = ("geom_friction", "actuator_gainprm", "actuator_biasprm", "actuator_forcerange")
"""Model fields this backend gives each world its own values of: those that need no derived constant."""

NCONMAX = 32
"""Contacts allocated per world: a braced robot makes at most ~10 (measured on level-21 brace episodes)."""
NJMAX = 160
"""Constraint rows allocated per world: those ~10 pyramidal contacts make ~42."""


def _import_warp():
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as e:
        raise ImportError(
            f"env.sim.backend='warp' needs {e.name}: pip install 'astrostab[warp]' "
            "(warp-lang and mujoco-warp; a CUDA GPU is optional)"
        ) from e
    wp.config.quiet = True
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)  # no line per kernel module loaded
    return wp, mjw


def warp_device(device: str) -> str:
    """The Warp device for a torch device string: `cpu` -> `cpu`, `cuda` -> `cuda:0`, `cuda:1` -> `cuda:1`."""
    dev = torch.device(device)
    if dev.type == "cpu":
        return "cpu"
    if dev.type == "cuda":
        return f"cuda:{dev.index if dev.index is not None else torch.cuda.current_device()}"
    raise ValueError(f"the warp backend runs on cpu or cuda devices, not {device!r}")


class WarpSim:
    """N worlds of one compiled model on MuJoCo Warp; the same operations as `RolloutSim`, on `device`."""

    def __init__(
        self,
        model: mujoco.MjModel,
        index: RobotIndex,
        num_worlds: int,
        substeps: int,
        nthread: int = 0,
        device: str = "cpu",
        world_fields: tuple[str, ...] = (),
    ):
        if num_worlds < 1:
            raise ValueError(f"num_worlds must be >= 1, got {num_worlds}")
        wp, mjw = _import_warp()
        self._wp, self._mjw = wp, mjw
        self.model, self.index = model, index
        self.num_worlds, self.substeps = num_worlds, substeps
        self.dt = model.opt.timestep * substeps
        self.device = torch.device(warp_device(device))
        self.wp_device = wp.get_device(warp_device(device))
        d = mujoco.MjData(model)
        mujoco.mj_forward(model, d)
        sizes = {"nconmax": NCONMAX, "njmax": NJMAX}
        with wp.ScopedDevice(self.wp_device):
            self._m = mjw.put_model(model)
            unsupported = set(world_fields) - set(WORLD_FIELDS)
            if unsupported:
                raise ValueError(f"the warp backend gives worlds their own {sorted(WORLD_FIELDS)} only, "
                                 f"not {sorted(unsupported)} (they need MuJoCo's derived constants per world)")
            for name in world_fields:  # a world axis before the graph is captured: written in place later
                arr = getattr(self._m, name)
                tiled = np.repeat(arr.numpy()[:1], num_worlds, axis=0)
                setattr(self._m, name, wp.array(tiled, dtype=arr.dtype, device=self.wp_device))
            self._d = mjw.put_data(model, d, nworld=num_worlds, **sizes)
            self._probe_d = mjw.put_data(model, d, nworld=num_worlds, **sizes)  # sensors at candidate states
        t = wp.to_torch
        self.qpos, self.qvel = t(self._d.qpos), t(self._d.qvel)
        self.sensordata = t(self._d.sensordata)
        self.time = t(self._d.time)
        self._ctrl, self._act, self._warm = t(self._d.ctrl), t(self._d.act), t(self._d.qacc_warmstart)
        self._probe = {k: t(getattr(self._probe_d, k)) for k in ("qpos", "qvel", "sensordata", "ctrl")}
        self.diverged = torch.zeros(num_worlds, dtype=torch.bool, device=self.device)
        self._sum = torch.zeros(2, num_worlds, device=self.device)  # per-world sums of qpos, qvel (the NaN test)
        self._joint_mid = torch.as_tensor(index.joint_mid, dtype=torch.float32, device=self.device)
        self._ctrl.copy_(self._joint_mid)
        self._graph = None
        if self.wp_device.is_cuda:  # compile the kernels with one step, then capture the substeps once
            # torch (MDP, PPO) and Warp (physics) order their work on the device by events between their streams
            self._torch_stream = wp.stream_from_torch(self.device)
            self._warp_stream = wp.get_stream(self.wp_device)
            with wp.ScopedDevice(self.wp_device):
                self._substeps()
                with wp.ScopedCapture() as capture:
                    self._substeps()
                self._graph = capture.graph
            self.set_state(np.arange(num_worlds), d.qpos[None], d.qvel[None], d.sensordata[None])

    def _substeps(self) -> None:
        for _ in range(self.substeps):
            self._mjw.step(self._m, self._d)

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> None:
        """Reset worlds `ids` to (k, nq) positions and (k, nv) velocities at time 0, with their sensors (k, ns)."""
        i = torch.as_tensor(np.asarray(ids), dtype=torch.long, device=self.device)
        f = {"dtype": torch.float32, "device": self.device}
        self.qpos[i] = torch.as_tensor(qpos, **f)
        self.qvel[i] = torch.as_tensor(qvel, **f)
        self.sensordata[i] = torch.as_tensor(sensordata, **f)
        self.time[i] = 0.0
        self._act[i] = 0.0
        self._warm[i] = 0.0
        self.diverged[i] = False

    def step(self, targets: torch.Tensor) -> torch.Tensor:
        """Advance every world by `substeps` physics steps holding `targets` (N, nu); return `diverged` (N,)."""
        self._ctrl.copy_(targets)
        if self._graph is not None:
            self._warp_stream.wait_stream(self._torch_stream)  # the targets torch just wrote
            self._wp.capture_launch(self._graph, stream=self._warp_stream)
            self._torch_stream.wait_stream(self._warp_stream)  # torch reads the new state after the physics
        else:
            with self._wp.ScopedDevice(self.wp_device):
                self._substeps()
        q, v = self._sum
        torch.sum(self.qpos, dim=-1, out=q)
        torch.sum(self.qvel, dim=-1, out=v)
        q.add_(v).sub_(q)  # 0 where the state is finite, NaN where a NaN or an Inf entered it
        torch.ne(q, q, out=self.diverged)
        return self.diverged

    def probe_sensors(self, states: np.ndarray) -> np.ndarray:
        """Sensor values at each of k candidate full-physics states (k, nstate), without changing any world."""
        out = np.empty((states.shape[0], self.model.nsensordata))
        f = {"dtype": torch.float32, "device": self.device}
        p = self._probe
        for lo in range(0, states.shape[0], self.num_worlds):
            chunk = states[lo : lo + self.num_worlds]
            k = chunk.shape[0]
            p["qpos"][:k] = torch.as_tensor(chunk[:, self.index.qpos], **f)
            p["qvel"][:k] = torch.as_tensor(chunk[:, self.index.qvel], **f)
            p["ctrl"][:k] = self._joint_mid
            with self._wp.ScopedDevice(self.wp_device):
                if self.wp_device.is_cuda:
                    self._warp_stream.wait_stream(self._torch_stream)
                self._mjw.forward(self._m, self._probe_d)
                if self.wp_device.is_cuda:
                    self._torch_stream.wait_stream(self._warp_stream)
            out[lo : lo + k] = p["sensordata"][:k].double().cpu().numpy()
        return out

    def set_world_fields(self, ids: np.ndarray, fields: dict[str, np.ndarray], recompute_constants: bool) -> None:
        """Write worlds `ids`' own values (k, ...) of fields given a world axis at construction (`world_fields`)."""
        if recompute_constants:
            raise ValueError("the warp backend does not recompute MuJoCo's derived constants per world")
        i = torch.as_tensor(np.asarray(ids), dtype=torch.long, device=self.device)
        for name, value in fields.items():
            view = self._wp.to_torch(getattr(self._m, name))
            if view.shape[0] != self.num_worlds:
                raise ValueError(f"model field {name!r} has no world axis: pass it in world_fields at construction")
            view[i] = torch.as_tensor(value, dtype=view.dtype, device=self.device).reshape(len(i), *view.shape[1:])

    def world_field(self, name: str) -> torch.Tensor:
        """A model field as the worlds see it ((N, ...) where it has a world axis), on the device."""
        return self._wp.to_torch(getattr(self._m, name))

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Every world's state, last sensors and solver warm start (copies on the CPU), to continue exactly."""
        names = {"sim_qpos": self.qpos, "sim_qvel": self.qvel, "sim_act": self._act, "sim_time": self.time,
                 "sim_warmstart": self._warm, "sim_sensor": self.sensordata}
        return {k: v.detach().cpu().clone() for k, v in names.items()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore what `state_dict` returned; a state of another backend, model or world count is a ValueError."""
        if "sim_qpos" not in state:
            raise ValueError("sim state was saved by another simulation backend (no sim_qpos); resume it with that")
        if tuple(state["sim_qpos"].shape) != tuple(self.qpos.shape):
            raise ValueError(f"sim state has qpos shape {tuple(state['sim_qpos'].shape)}, "
                             f"this simulator {tuple(self.qpos.shape)}")
        for key, dst in (("sim_qpos", self.qpos), ("sim_qvel", self.qvel), ("sim_act", self._act),
                         ("sim_time", self.time), ("sim_warmstart", self._warm), ("sim_sensor", self.sensordata)):
            dst.copy_(state[key])

    def close(self) -> None:
        """Drop the CUDA graph and device arrays."""
        self._graph = None
