"""What each physics lever could buy, timed on states the env really visits (prints figures; not a test).

Records the start state and targets of every world and policy step of the env under random actions
N(0, 0.3) (wall contacts included), then replays them through `mj_step` on one core for each variant
of the model. The variants are upper bounds, not proposals: `no self-collision` removes every
robot-robot pair (the paper keeps full-body self-collision, so filtering can only ever remove the
pairs that cannot touch, i.e. less than this), `no contacts` removes all collision work and contact
constraints. They show which lever is worth its fidelity checks.

    python benchmarks/physics_levers.py --envs 16 --steps 50 --repeats 3            # free float
    python benchmarks/physics_levers.py --envs 16 --steps 100 --level 21 --brace  # braced on the walls
"""

from __future__ import annotations

import argparse
import copy
import re
import time

import mujoco
import numpy as np
import torch

from astrostab.bench import ReplayPhysics
from astrostab.robot import SCENE_XML
from astrostab.tasks import make_env
from astrostab.tasks.recipes import paper_env as paper

ASSETS = SCENE_XML.parent


def visited(num_envs: int, steps: int, seed: int, level: int, brace: bool
            ) -> tuple[mujoco.MjModel, np.ndarray, np.ndarray]:
    """The env's model, and the (state, targets) of every world at every policy step under random actions.

    With `brace`, the actions are the brace posture (robot.POSTURES) plus the same noise, so the robot
    spends the recording wedged against floor and ceiling, i.e. with wall contacts every step.
    """
    cfg = paper()
    if brace:
        cfg.actions.mode, cfg.actions.residual_center, cfg.actions.target_filter = "residual", "brace", 0.95
    env = make_env(num_envs=num_envs, seed=seed, cfg=cfg)
    env.curriculum.pin(level)
    env.reset()
    gen = torch.Generator().manual_seed(seed)
    actions = torch.stack([(torch.randn(num_envs, env.num_actions, generator=gen) * 0.3).clamp(-1, 1)
                           for _ in range(steps)])
    replay = ReplayPhysics(env.sim.model, num_envs, 1, cfg.sim.substeps)
    replay.record(env, actions, steps)  # each step's start states and the targets held over its substeps
    replay.close()
    model = env.sim.model
    env.close()
    return model, np.concatenate(replay.starts), np.concatenate(replay.controls[:, :, 0])


def variants(base: mujoco.MjModel) -> dict[str, tuple[mujoco.MjModel, int]]:
    """name -> (model, physics steps per 10 ms policy step)."""
    out: dict[str, tuple[mujoco.MjModel, int]] = {"baseline (1 ms, Newton 50 it.)": (base, 10)}
    robot = base.geom_bodyid > 0
    m = copy.deepcopy(base)
    m.geom_contype[robot], m.geom_conaffinity[robot] = 2, 1  # robot: touches walls (contype 1)...
    m.geom_contype[~robot], m.geom_conaffinity[~robot] = 1, 2  # ...never itself
    out["no self-collision (bound)"] = (m, 10)
    m = copy.deepcopy(base)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    out["no contacts at all (bound)"] = (m, 10)
    out["box walls"] = (box_walls_model(base.opt.timestep), 10)
    m = copy.deepcopy(base)
    m.opt.iterations = 10
    out["Newton 10 iterations"] = (m, 10)
    m = copy.deepcopy(base)
    m.opt.timestep = 0.002
    out["2 ms timestep (5 substeps)"] = (m, 5)
    return out


def box_walls_model(timestep_s: float) -> mujoco.MjModel:
    """The scene with each wall plane replaced by a 0.1 m thick box whose inner face is the plane.

    A plane has no finite bounding volume, so the broad phase pairs it with every robot geom every
    step; boxes let it cull the far walls.
    """
    scene = (ASSETS / "scene.xml").read_text().replace('type="plane"', 'type="box"')

    def outward(match: re.Match) -> str:
        pos = np.array(match.group(2).split(), float)
        zaxis = np.array(match.group(3).split(), float)
        size = np.array(match.group(4).split(), float)
        shifted = " ".join(f"{v:.4f}" for v in pos - 0.05 * zaxis)
        grown = f"{size[0] + 0.1:.4f} {size[1] + 0.1:.4f} 0.05"
        return f'{match.group(1)}pos="{shifted}" zaxis="{match.group(3)}" size="{grown}"'

    scene = re.sub(r'(<geom name="wall_\w+" class="wall" )pos="([^"]+)" zaxis="([^"]+)" size="([^"]+)"', outward, scene)
    assets = {"astronaut.xml": (ASSETS / "astronaut.xml").read_bytes()}
    model = mujoco.MjModel.from_xml_string(scene, assets)
    model.opt.timestep = timestep_s
    return model


def rate(model: mujoco.MjModel, substeps: int, states: np.ndarray, controls: np.ndarray, repeats: int
         ) -> tuple[float, float]:
    """(policy steps/s, mean contacts) of replaying every recorded (state, targets) for `substeps` steps."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    data = mujoco.MjData(model)
    best, ncon, n = 0.0, 0, 0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for state, ctrl in zip(states, controls, strict=True):
            mujoco.mj_setState(model, data, state, spec)
            data.ctrl[:] = ctrl
            for _ in range(substeps):
                mujoco.mj_step(model, data)
                ncon += data.ncon
                n += 1
        best = max(best, len(states) / (time.perf_counter() - t0))
    return best, ncon / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--steps", type=int, default=50, help="policy steps recorded per env")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--level", type=int, default=1, help="curriculum level the env is pinned at")
    ap.add_argument("--brace", action="store_true", help="record while braced (wall contacts every step)")
    args = ap.parse_args()
    model, states, controls = visited(args.envs, args.steps, 0, args.level, args.brace)
    print(f"{len(states)} visited (state, targets) pairs, one core, best of {args.repeats}")
    rows = [(name, *rate(m, k, states, controls, args.repeats)) for name, (m, k) in variants(model).items()]
    base = rows[0][1]
    for name, sps, ncon in rows:
        print(f"  {name:32s} {sps:8,.0f} policy steps/s  x{sps / base:.2f}   contacts/step {ncon:5.1f}")


if __name__ == "__main__":
    main()
