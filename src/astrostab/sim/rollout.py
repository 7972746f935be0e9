"""Backend `rollout` (the default): N native MuJoCo worlds stepped by one persistent `mujoco.rollout.Rollout`.

One `step()` is one rollout call of `substeps` physics steps for all worlds, on a thread pool
with one thread per core. All arrays are preallocated; `qpos`, `qvel` and `sensordata` are
zero-copy torch views that stay valid for the simulator's lifetime.

Divergence: when MuJoCo raises a warning inside a rollout (bad acceleration, NaN state), the
rollout of that world stops early and its remaining states repeat the last one. Its time then
lags the expected time, which `step()` reports per world in `diverged`.
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np
import torch
from mujoco import rollout

from astrostab.robot import RobotIndex


class RolloutSim:
    """N worlds of one compiled model, stepped together on CPU threads; state is `[time, qpos, qvel, act]` per world."""

    def __init__(self, model: mujoco.MjModel, index: RobotIndex, num_worlds: int, substeps: int, nthread: int = 0):
        if num_worlds < 1:
            raise ValueError(f"num_worlds must be >= 1, got {num_worlds}")
        self.model = model
        self.index = index
        self.num_worlds = num_worlds
        self.substeps = substeps
        self.nthread = nthread if nthread > 0 else (os.cpu_count() or 1)
        self.dt = model.opt.timestep * substeps
        self._rollout = rollout.Rollout(nthread=self.nthread)
        self._datas = [mujoco.MjData(model) for _ in range(max(self.nthread, 1))]
        self._models = [model] * num_worlds  # skip_checks needs one model per world
        self._probe_models = self._models  # probes judge candidate starts on the default model
        n, ns, nu = num_worlds, index.nstate, model.nu
        self.state = np.zeros((n, ns))  # current state of every world
        self._control = np.zeros((n, substeps, nu))  # targets held over the substeps
        self._traj = np.zeros((n, substeps, ns))
        self._sens = np.zeros((n, substeps, model.nsensordata))
        self.sensor = np.zeros((n, model.nsensordata))  # sensors of the last substep
        self._t_expected = np.zeros(n)
        self._diverged = np.zeros(n, dtype=bool)
        # probe buffers: one-step rollouts that evaluate sensors at candidate states
        self._probe_ctrl = np.zeros((n, 1, nu))
        self._probe_traj = np.zeros((n, 1, ns))
        self._probe_sens = np.zeros((n, 1, model.nsensordata))
        # zero-copy torch views
        state_t = torch.from_numpy(self.state)
        self.qpos = state_t[:, index.qpos]
        self.qvel = state_t[:, index.qvel]
        self.time = state_t[:, 0]
        self.sensordata = torch.from_numpy(self.sensor)
        self.diverged = torch.from_numpy(self._diverged)
        self._ctrl_view = torch.from_numpy(self._control)

    def set_state(self, ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, sensordata: np.ndarray) -> None:
        """Reset worlds `ids` to (k, nq) positions and (k, nv) velocities at time 0, with their sensors (k, ns)."""
        self.state[ids] = 0.0
        self.state[ids, self.index.qpos] = qpos
        self.state[ids, self.index.qvel] = qvel
        self.sensor[ids] = sensordata
        self._diverged[ids] = False

    def step(self, targets: torch.Tensor) -> torch.Tensor:
        """Advance every world by `substeps` physics steps holding `targets` (N, nu); return `diverged` (N,)."""
        self._ctrl_view.copy_(targets.unsqueeze(1).expand_as(self._ctrl_view))
        np.add(self.state[:, 0], self.substeps * self.model.opt.timestep, out=self._t_expected)
        self._rollout.rollout(
            self._models,
            self._datas,
            self.state,
            self._control,
            nstep=self.substeps,
            skip_checks=True,
            state=self._traj,
            sensordata=self._sens,
        )
        self.state[:] = self._traj[:, -1]
        self.sensor[:] = self._sens[:, -1]
        # a world that stopped early lags in time; a NaN state fails the comparison too
        lag = np.abs(self.state[:, 0] - self._t_expected)
        np.logical_not(lag < 0.5 * self.model.opt.timestep, out=self._diverged)
        return self.diverged

    def probe_sensors(self, states: np.ndarray) -> np.ndarray:
        """Sensor values at each of k candidate full-physics states (k, nstate), without changing any world."""
        k = states.shape[0]
        ctrl, traj, sens = self._probe_ctrl[:k], self._probe_traj[:k], self._probe_sens[:k]
        ctrl[:, 0] = self.index.joint_mid
        self._rollout.rollout(
            self._probe_models[:k],
            self._datas,
            np.ascontiguousarray(states),
            ctrl,
            nstep=1,
            skip_checks=True,
            state=traj,
            sensordata=sens,
        )
        # rollout records the sensors computed inside mj_step, i.e. at the state before integration
        return sens[:, 0].copy()

    def set_world_fields(self, ids: np.ndarray, fields: dict[str, np.ndarray], recompute_constants: bool) -> None:
        """Write model fields (k, ...) of worlds `ids` into their own models (copied from the default on first use);
        with `recompute_constants`, MuJoCo's derived constants of those models follow (mj_setConst)."""
        if self._models is self._probe_models:
            self._models = [copy.copy(self.model) for _ in range(self.num_worlds)]
        scratch = self._datas[0]
        for j, i in enumerate(ids.tolist()):
            m = self._models[i]
            for name, value in fields.items():
                getattr(m, name)[...] = value[j]
            if recompute_constants:
                mujoco.mj_setConst(m, scratch)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Every world's full physics state and last sensors (copies), to continue bit for bit."""
        return {"sim_state": torch.from_numpy(self.state.copy()), "sim_sensor": torch.from_numpy(self.sensor.copy())}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore what `state_dict` returned; a state of another backend, model or world count is a ValueError."""
        if "sim_state" not in state:
            raise ValueError("sim state was saved by another simulation backend (no sim_state); resume it with that")
        if tuple(state["sim_state"].shape) != self.state.shape:
            shape = tuple(state["sim_state"].shape)
            raise ValueError(f"sim state has shape {shape}, this simulator {self.state.shape}")
        self.state[:] = state["sim_state"].numpy()
        self.sensor[:] = state["sim_sensor"].numpy()

    def close(self) -> None:
        """Stop the thread pool."""
        if self._rollout is not None:
            self._rollout.close()
            self._rollout = None
