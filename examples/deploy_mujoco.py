"""Reference controller for an `astrostab export` directory: plain MuJoCo + onnxruntime + numpy, no astrostab.

It reads only what the export wrote (policy_contract.json v2, policy.onnx, the MJCF beside them), runs the policy
closed loop on episodes drawn from the paper's start distribution at a curriculum level, judges them by the
paper's terminations and eq. (1), and prints the success rate and the end reasons:

    python examples/deploy_mujoco.py EXPORT_DIR --level final --episodes 150

`Controller` is the part a robot needs (frame stack, action map, low-pass); `Judge` and `sample_start` are the
evaluation around it. Numbers of the task (thresholds, ranges) come from the contract's `task` section; the
comments name the paper table each comes from.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter, deque
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import onnxruntime as ort

CONTRACT_VERSION = 2
"""The policy_contract.json version this controller reads."""
FRAME_NAMES = ("joint_pos", "joint_vel", "base_ang_vel", "base_euler", "last_action", "q_diff")
"""Table 1's actor frame entries; the contract gives their slices."""


class ContractError(ValueError):
    """The export directory cannot drive this controller (missing file, wrong version, inconsistent model)."""


def load_contract(export_dir: str | Path) -> dict:
    """policy_contract.json of `export_dir`, refused unless it is version 2 (older ones lack the action map)."""
    path = Path(export_dir) / "policy_contract.json"
    if not path.is_file():
        raise ContractError(f"{path} does not exist: not an `astrostab export` directory")
    doc = json.loads(path.read_text())
    check_version(doc, path)
    return doc


def check_version(doc: dict, where: str | Path = "contract") -> None:
    """One clear error for a contract of another version."""
    version = doc.get("contract_version")
    if version != CONTRACT_VERSION:
        raise ContractError(
            f"{where}: contract_version {version}, this controller needs {CONTRACT_VERSION}; "
            "re-export the checkpoint with a current `astrostab export`"
        )


# ---------------------------------------------------------------- quaternions (w, x, y, z), Hamilton product
def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_rotate_inverse(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World-frame vector v in the frame of orientation q."""
    return quat_mul(quat_mul(quat_conj(q), np.array([0.0, *v])), q)[1:]


def euler_zyx(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw of q, intrinsic Z-Y-X (the contract's euler_convention)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(min(max(2.0 * (w * y - z * x), -1.0), 1.0))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def attitude_error(q: np.ndarray, target: np.ndarray) -> float:
    """Eq. (1): dtheta = 2 arccos(clamp(|q . q_target|, 0, 1)), rad."""
    return 2.0 * math.acos(min(max(abs(float(np.dot(q, target))), 0.0), 1.0))


def base_quat(data: mujoco.MjData) -> np.ndarray:
    """The free joint's orientation qpos[3:7], normalized."""
    q = np.array(data.qpos[3:7])
    return q / np.linalg.norm(q)


# ---------------------------------------------------------------- the controller
class Controller:
    """The exported policy as a stateful joint-target controller, built from the contract alone.

    `reset(qpos, qvel)` starts an episode; then per policy step `targets()` runs the policy on the frame stack and
    returns q_tar, and `step(q_tar)` holds it for the policy step's physics and pushes the new frame.
    """

    def __init__(self, export_dir: str | Path, contract: dict | None = None):
        self.dir = Path(export_dir)
        c = load_contract(self.dir) if contract is None else contract
        check_version(c)
        self.contract = c
        self.model = mujoco.MjModel.from_xml_path(str(self.dir / c["model"]))
        self.data = mujoco.MjData(self.model)
        phys = c["physics"]
        if self.model.opt.timestep != phys["timestep_s"]:
            raise ContractError(f"{c['model']}: timestep {self.model.opt.timestep} s, contract {phys['timestep_s']} s")
        cone = ("pyramidal", "elliptic")[int(self.model.opt.cone)]
        if cone != phys.get("cone", cone):
            raise ContractError(f"{c['model']}: {cone} friction cone, contract {phys['cone']}")
        self.substeps = int(phys["substeps"])
        self._check_joints(c["joints"]["names"])
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1  # batch-1 inference gains nothing
        self.session = ort.InferenceSession(str(self.dir / "policy.onnx"), options, providers=["CPUExecutionProvider"])
        j, a = c["joints"], c["action_map"]
        self.lower, self.upper = np.asarray(j["lower_rad"]), np.asarray(j["upper_rad"])
        self.obs_offset = np.asarray(j["obs_offset_rad"])
        self.clip = tuple(a["clip"])
        self.center, self.scale = np.asarray(a["center_rad"]), np.asarray(a["scale_rad"])
        self.filter, self.filter_init = float(a["filter"]), np.asarray(a["filter_init_rad"])
        self.frames, self.frame_dim = int(c["frames"]), int(c["frame_dim"])
        self.slices = {e["name"]: slice(*e["slice"]) for e in c["frame_layout"]}
        self.has_goal = "goal" in self.slices  # a task with a goal: its frames end with it (base frame)
        if set(self.slices) - {"goal"} != set(FRAME_NAMES):
            raise ContractError(f"frame_layout names {sorted(self.slices)}, expected {sorted(FRAME_NAMES)} "
                                "(and 'goal' for a task with a goal)")
        ta = c["target_attitude"]
        self.target_mode = ta["mode"]
        if self.target_mode not in ("start", "fixed"):
            raise ContractError(f"target_attitude.mode {self.target_mode!r}, expected 'start' or 'fixed'")
        self.fixed_target = None if ta["quat_wxyz"] is None else np.asarray(ta["quat_wxyz"], dtype=float)
        self.stack = np.zeros((self.frames, self.frame_dim), dtype=np.float32)
        self.action = np.zeros(len(self.center))
        self.q_tar = self.filter_init.copy()
        self.target_quat = np.array([1.0, 0.0, 0.0, 0.0])
        self.goal = np.zeros(3)

    def _check_joints(self, names: list[str]) -> None:
        """The contract's joint order must be the MJCF's: hinges after the free joint, one actuator each."""
        m = self.model
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
        if min(ids) < 0 or list(m.jnt_qposadr[ids]) != list(range(7, 7 + len(names))) or m.nq != 7 + len(names):
            raise ContractError(f"{self.contract['model']}: joints do not follow joints.names after a free joint")
        if m.nu != len(names) or list(m.actuator_trnid[:, 0]) != ids:
            raise ContractError(f"{self.contract['model']}: actuators do not follow joints.names")

    def reset(self, qpos: np.ndarray, qvel: np.ndarray, goal: np.ndarray | None = None) -> None:
        """Start an episode at (qpos, qvel): its target attitude, a cleared history, the filter's initial q_tar;
        a task with a goal also needs the episode's goal point (world frame, m)."""
        if self.has_goal and goal is None:
            raise ContractError("this policy's frames end with a goal: reset(qpos, qvel, goal) needs the goal point")
        self.goal = np.zeros(3) if goal is None else np.asarray(goal, dtype=float)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        self.target_quat = base_quat(d) if self.target_mode == "start" else self.fixed_target
        self.action = np.zeros(len(self.center))
        self.q_tar = self.filter_init.copy()
        self.stack[:] = 0.0
        self.stack[-1] = self.frame()

    def frame(self) -> np.ndarray:
        """Table 1's actor frame of the current state, laid out by the contract's frame_layout."""
        d, s = self.data, self.slices
        q = base_quat(d)
        q_diff = quat_mul(quat_conj(self.target_quat), q)
        f = np.empty(self.frame_dim)
        f[s["joint_pos"]] = d.qpos[7:] - self.obs_offset
        f[s["joint_vel"]] = d.qvel[6:]
        f[s["base_ang_vel"]] = d.qvel[3:6]  # free joint: body-frame angular velocity (the IMU's gyro)
        f[s["base_euler"]] = euler_zyx(q)
        f[s["last_action"]] = self.action
        f[s["q_diff"]] = -q_diff if q_diff[0] < 0 else q_diff
        if self.has_goal:
            f[s["goal"]] = quat_rotate_inverse(q, self.goal - d.qpos[0:3])
        return f.astype(np.float32)

    def targets(self) -> np.ndarray:
        """Run the policy on the frame stack (oldest to newest): the joint targets for the next policy step."""
        (out,) = self.session.run(["actions"], {"obs": self.stack.reshape(1, -1)})
        a = np.clip(out[0].astype(np.float64), *self.clip)
        mapped = np.clip(self.center + self.scale * a, self.lower, self.upper)
        self.q_tar = self.filter * self.q_tar + (1.0 - self.filter) * mapped if self.filter > 0.0 else mapped
        self.action = a
        return self.q_tar.copy()

    def step(self, q_tar: np.ndarray) -> bool:
        """Hold q_tar for one policy step of physics and push the frame reached; True if the physics diverged."""
        m, d = self.model, self.data
        d.ctrl[:] = q_tar
        warnings = sum(w.number for w in d.warning)
        d.qacc_warmstart[:] = 0.0  # training stepped through mujoco.rollout: a zero warmstart per policy step
        for _ in range(self.substeps):
            mujoco.mj_step(m, d)
        self.stack[:-1] = self.stack[1:]
        self.stack[-1] = self.frame()
        state = np.concatenate([d.qpos, d.qvel])
        return sum(w.number for w in d.warning) > warnings or not bool(np.isfinite(state).all())


# ---------------------------------------------------------------- the task around it
@dataclass(frozen=True)
class Level:
    """One curriculum level's start ranges (Table 5) and thresholds (Table 6; w_min is astrostab's)."""

    level: int
    lin_vel_range_mps: tuple[float, float, float]
    euler_range_deg: tuple[float, float, float]
    lin_vel_min_mps: float
    lin_vel_max_mps: float
    attitude_min_deg: float
    attitude_max_deg: float
    ang_vel_min_radps: float
    goal_distance_m: float = 0.0  # a task with a goal: start-to-goal distance


def level_of(contract: dict, level: int | str) -> Level:
    """Level `level` ("final" or 1..final_level) of the contract's task."""
    t = contract["task"]
    n = t["final_level"] if level == "final" else int(level)
    if not 1 <= n <= t["final_level"]:
        raise ContractError(f"level {level} is outside 1..{t['final_level']}")
    row = next(r for r in t["levels"] if r["level"] == n)
    return Level(**{k: tuple(v) if isinstance(v, list) else v for k, v in row.items()})


def _robot_touches_world(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray | None = None) -> bool:
    """Any contact between a robot geom (all, or `geoms`) and a geom of the world body (the capsule)."""
    for c in data.contact[: data.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        for mine, other in ((g1, g2), (g2, g1)):
            robot = model.geom_bodyid[mine] != 0 if geoms is None else mine in geoms
            if robot and model.geom_bodyid[other] == 0:
                return True
    return False


class Judge:
    """Section 3.1's end conditions after each policy step, with eq. (1) success held for the dwell window."""

    def __init__(self, contract: dict, model: mujoco.MjModel, level: Level):
        t = contract["task"]
        self.level = level
        half = np.asarray(t["capsule_interior_m"]) / 2.0  # Section 4: capsule interior, centred on the origin
        self.lower, self.upper = -half + t["bounds_margin_m"], half - t["bounds_margin_m"]
        self.dwell = int(t["success_dwell_steps"])
        self.ang_judge = t["ang_vel_judge"]
        self.ang_vel_max = float(t["ang_vel_max_radps"])
        self.max_steps = int(t["episode_length_steps"])  # Table 8: episode length
        self.priority = tuple(t["end_priority"])
        self.goal_radius = t["goal"]["success_radius_m"] if "goal" in t else None
        self.collision_geoms = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in t["collision_geoms"]]
        )
        self.model = model
        self.reset()

    def reset(self) -> None:
        """A new episode: no steps, no calm steps, an empty dwell window."""
        self.steps = self.calm_steps = 0
        self.window: deque[np.ndarray] = deque(maxlen=self.dwell)

    def __call__(self, data: mujoco.MjData, target: np.ndarray, diverged: bool,
                 goal: np.ndarray | None = None) -> str | None:
        """The end reason of the step just taken (the first of end_priority that holds), None to go on; a task
        with a goal judges success at `goal` (world frame)."""
        lv = self.level
        q = base_quat(data)
        pos = np.array(data.qpos[0:3])
        lin = float(np.linalg.norm(quat_rotate_inverse(q, np.array(data.qvel[0:3]))))  # ||v^b||, eq. (1)
        w = np.array(data.qvel[3:6])  # w^b, eq. (1)
        ang = float(np.linalg.norm(w))
        dtheta = attitude_error(q, target)
        self.steps += 1
        self.window.append(w if self.ang_judge == "window_vector_mean" else np.array(ang))
        if self.ang_judge == "window_vector_mean":  # ||mean w|| over the dwell window
            judged = float(np.linalg.norm(sum(self.window) / self.dwell))
        elif self.ang_judge == "window_mean":  # mean ||w|| over the dwell window
            judged = float(sum(self.window)) / self.dwell
        else:
            judged = ang
        calm = lin <= lv.lin_vel_min_mps and dtheta <= math.radians(lv.attitude_min_deg)  # eq. (1), Table 6
        if self.ang_judge == "instant":
            calm = calm and ang <= lv.ang_vel_min_radps
        if self.goal_radius is not None:  # the task's goal: success only within its radius
            if goal is None:
                raise ContractError("this task has a goal: the judge needs the episode's goal point")
            calm = calm and float(np.linalg.norm(np.asarray(goal) - pos)) <= self.goal_radius
        self.calm_steps = self.calm_steps + 1 if calm else 0
        ends = {
            "diverged": diverged,
            "collision": _robot_touches_world(self.model, data, self.collision_geoms),  # condition 1
            "out_of_bounds": bool(np.any(pos < self.lower) or np.any(pos > self.upper)),  # condition 2
            "overspeed": lin >= lv.lin_vel_max_mps or ang >= self.ang_vel_max,  # condition 3, Table 6
            "orientation_deviation": dtheta >= math.radians(lv.attitude_max_deg),  # condition 4, Table 6
            "success": self.calm_steps >= self.dwell and judged <= lv.ang_vel_min_radps,  # condition 6, eq. (1)
            "time_out": self.steps >= self.max_steps,  # condition 5
        }
        return next((r for r in self.priority if ends[r]), None)


def place_goal(task: dict, qpos: np.ndarray, home: np.ndarray, level: Level, rng: np.random.Generator) -> np.ndarray:
    """The contract's task.goal.placement: move the start along x (in place) and return the goal point."""
    g, s = task["goal"], task["start"]
    d = level.goal_distance_m
    sign = 1.0 if rng.integers(2) else -1.0
    spread = max(abs(s["base_pos_x_m"][0]), abs(s["base_pos_x_m"][1]), 1e-9)
    shrink = min(1.0, max(0.0, (g["x_limit_m"] - d / 2) / spread))
    qpos[0] = home[0] - sign * d / 2 + (qpos[0] - home[0]) * shrink
    goal = home[0:3].copy()
    goal[0] = qpos[0] + sign * d
    return goal


def sample_start(ctrl: Controller, level: Level, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A start (qpos, qvel) of Table 4 around the `home` keyframe with Table 5's ranges, touching no wall, and
    its goal point (None for a task without one)."""
    task = ctrl.contract["task"]
    m, d, s = ctrl.model, ctrl.data, task["start"]
    home = np.array(m.key(ctrl.contract["model_keyframe"]).qpos)
    lower, upper = ctrl.lower, ctrl.upper
    for attempt in range(int(s["max_resample"]) + 1):
        qpos, qvel = home.copy(), np.zeros(m.nv)
        qpos[0] += rng.uniform(*s["base_pos_x_m"])  # Table 4: base position x
        qpos[1:3] += rng.uniform(*s["base_pos_yz_m"], size=2)  # Table 4: base position y, z
        axis = int(rng.integers(3))  # Table 5: a tilt about one Euler axis
        angle = math.radians(level.euler_range_deg[axis]) * rng.uniform(-1.0, 1.0)
        qpos[3:7] = [math.cos(angle / 2), 0.0, 0.0, 0.0]
        qpos[4 + axis] = math.sin(angle / 2)
        j = s["joint_pos_rad"]  # Table 4: joint position
        qpos[7:] = np.clip(home[7:] + rng.uniform(-j, j, size=len(lower)), lower, upper)
        v = np.asarray(level.lin_vel_range_mps)  # Table 5: linear velocity (world frame)
        qvel[0:3] = rng.uniform(-v, v)
        w = s["ang_vel_radps"]  # Table 4: angular velocity (base frame)
        qvel[3:6] = rng.uniform(-w, w, size=3)
        goal = place_goal(task, qpos, home, level, rng) if "goal" in task else None
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        if not _robot_touches_world(m, d):
            return qpos, qvel, goal
        if attempt == int(s["max_resample"]):  # Section 3.1 only asks for no contact: upright at mid-range
            qpos[3:] = home[3:]
    return qpos, qvel, goal


@dataclass
class Episode:
    """One closed-loop episode: the joint targets of every policy step and its end reason (None: cut at `steps`)."""

    targets: np.ndarray
    reason: str | None


def run_episode(
    ctrl: Controller, qpos0: np.ndarray, qvel0: np.ndarray, steps: int, judge: Judge | None = None,
    goal: np.ndarray | None = None,
) -> Episode:
    """Run the policy closed loop from (qpos0, qvel0) (toward `goal`, for a task with one) for up to `steps`
    policy steps (or until `judge` ends it)."""
    ctrl.reset(qpos0, qvel0, goal)
    if judge is not None:
        judge.reset()
    out, reason = [], None
    for _ in range(steps):
        q_tar = ctrl.targets()
        diverged = ctrl.step(q_tar)
        out.append(q_tar)
        if judge is not None:
            reason = judge(ctrl.data, ctrl.target_quat, diverged, ctrl.goal)
            if reason is not None:
                break
    return Episode(np.array(out).reshape(-1, len(ctrl.center)), reason)


def evaluate(ctrl: Controller, level: Level, episodes: int, seed: int) -> Counter:
    """End reasons of `episodes` episodes from starts drawn with `seed`."""
    rng = np.random.default_rng(seed)
    judge = Judge(ctrl.contract, ctrl.model, level)
    reasons: Counter = Counter()
    for _ in range(episodes):
        qpos, qvel, goal = sample_start(ctrl, level, rng)
        reasons[run_episode(ctrl, qpos, qvel, judge.max_steps, judge, goal).reason] += 1
    return reasons


def build_parser() -> argparse.ArgumentParser:
    """The command line, every default shown in --help."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("export_dir", help="directory written by `astrostab export`")
    p.add_argument("--level", default="final", help="curriculum level: 'final' (the last one) or an integer")
    p.add_argument("--episodes", type=int, default=150, help="episodes to run")
    p.add_argument("--seed", type=int, default=0, help="seed of the start states")
    return p


def main(argv: list[str] | None = None) -> int:
    """Command line: evaluate an export directory; a bad contract is one line on stderr and exit status 2."""
    args = build_parser().parse_args(argv)
    try:
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        level_arg = args.level if args.level == "final" else int(args.level)
        ctrl = Controller(args.export_dir)
        level = level_of(ctrl.contract, level_arg)
    except (ContractError, ValueError) as e:
        print(f"deploy_mujoco: error: {e}", file=sys.stderr)
        return 2
    reasons = evaluate(ctrl, level, args.episodes, args.seed)
    n = sum(reasons.values())
    print(f"{args.export_dir}: level {level.level}, {n} episodes, seed {args.seed}")
    print(f"success rate {reasons['success'] / n:.3f} ({reasons['success']}/{n})")
    for reason in ctrl.contract["task"]["end_priority"]:
        print(f"  {reason:22s} {reasons[reason]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
