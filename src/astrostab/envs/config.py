"""The environment config both tasks share: the paper's MDP (Section 3, Tables 1, 2, 4-7), typed.

Numbers the paper fixes carry their table/equation; numbers it leaves open are ours and are recorded in
docs/paper-map.md. A task folder (astrostab/tasks/) declares its MDP terms and target and builds its presets on it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from astrostab.config import ConfigError, bounded, check_ordered


@dataclass
class SimCfg:
    """Physics: paper Section 3.2, PD at 1000 Hz, policy at 100 Hz."""

    timestep_s: float = bounded(0.001, 0.0, 0.01, open_lo=True)
    """Physics step (paper: 1 kHz)."""
    substeps: int = bounded(10, 1, 100)
    """Physics steps per policy step (paper: 100 Hz policy over 1 kHz PD)."""
    num_threads: int = bounded(0, 0, 512)
    """Rollout threads; 0 means one per CPU core."""
    cone: Literal["pyramidal", "elliptic"] = "elliptic"
    """MuJoCo's friction cone (ours; the paper's PhysX is silent): `pyramidal`, the scene's before, lets a braced
    limb creep under a steady load at a speed that grows with the friction coefficient (docs/experiments.md, FC1)."""
    backend: Literal["rollout", "warp"] = "rollout"
    """Simulation backend (astrostab.sim.BACKENDS): `rollout` = native MuJoCo stepped by mujoco.rollout on CPU
    threads; `warp` = MuJoCo Warp on the env's device (a CUDA GPU or Warp's CPU device; astrostab[warp])."""


@dataclass
class ActionCfg:
    """Action map. `absolute` is eq. (4); `residual` is ours: targets = centre posture + scale * a."""

    mode: Literal["absolute", "residual"] = "absolute"
    """`absolute`: eq. (4), the action spans each joint's range; `residual` (ours): centre posture + scale x a."""
    residual_scale_rad: float = bounded(0.5, 0.0, 3.2, open_lo=True)
    """Half-width of the residual map around its centre posture (clipped to the joint range)."""
    residual_center: Literal["nominal", "brace"] = "nominal"
    """Centre of the residual map (ours): the mid-range pose, or `robot.POSTURES["brace"]` (wedged
    between floor and ceiling), so that action 0 already braces and the policy learns corrections."""
    target_filter: float = bounded(0.0, 0.0, 0.99)
    """Ours: first-order low-pass on joint targets, q_tar <- f q_tar + (1 - f) map(a); 0 is the paper."""


@dataclass
class ObservationCfg:
    """Table 1 frames, stacked oldest to newest (Table 8: 15 actor frames, 3 critic frames)."""

    actor_frames: int = bounded(15, 1, 64)
    """Frames in the actor's observation (Table 8: 15)."""
    critic_frames: int = bounded(3, 1, 64)
    """Frames in the critic's observation (Table 8: 3)."""
    goal: bool = False
    """Ours: each frame ends with the goal relative to the base (3 rows; actor 91, critic 102). A task with a
    goal (`traverse`) sets it, and the env refuses a config that disagrees with its task's MDP."""


@dataclass
class RewardCfg:
    """Table 2: one scale per row (the sign lives in the scale) and the kernels' constants."""

    lin_vel_exp: float = bounded(1.6)
    """Table 2 scale of exp(-lin_vel_rate ||v||): stop the drift."""
    ang_vel_exp: float = bounded(1.9)
    """Table 2 scale of exp(-ang_vel_rate ||w||): stop the spin."""
    orientation_exp: float = bounded(2.3)
    """Table 2 scale of exp(-orientation_rate dtheta): hold the target attitude."""
    joint_extension_exp: float = bounded(1.8)
    """Table 2 scale of exp(-|elbow|) + exp(-|knee|): extended limbs."""
    dof_pos_limits: float = bounded(-0.8)
    """Table 2 scale of the joint-limit violation (rad)."""
    action_smoothness: float = bounded(-0.05)
    """Table 2 scale of ||a_t - 2 a_{t-1} + a_{t-2}||."""
    limb_large_contact: float = bounded(-0.02)
    """Table 2 scale of the limb contact force above the threshold (N, clipped)."""
    joint_torques: float = bounded(-1e-6)
    """Table 2 scale of ||tau|| (N m)."""
    joint_vel: float = bounded(-1e-4)
    """Table 2 scale of ||qdot|| (rad/s)."""
    joint_acc: float = bounded(-1e-8)
    """Table 2 scale of ||qddot||^2 ((rad/s^2)^2)."""
    limb_wall_contact: float = bounded(0.0)
    """Ours: reward per hand/foot touching a wall, to help discover bracing."""
    goal_progress: float = bounded(0.0)
    """Ours, tasks with a goal: scale of the speed toward the goal (a fraction of the cruise speed)."""
    lin_vel_rate: float = bounded(4.0, 0.0)
    """exp(-4 ||v||), Table 2."""
    ang_vel_rate: float = bounded(3.5, 0.0)
    """exp(-3.5 ||w||), Table 2."""
    orientation_rate: float = bounded(4.0, 0.0)
    """exp(-4 dtheta), Table 2."""
    contact_force_threshold_n: float = bounded(350.0, 0.0)
    """Limb force above which `limb_large_contact` penalizes (ours; Table 2 gives none)."""
    contact_force_clip_n: float = bounded(100.0, 0.0)
    """Per-limb cap of the penalized excess force (ours)."""
    scale_by_dt: bool = True
    """Multiply immediate-reward scales by the policy dt (legged_gym / humanoid-gym convention)."""


@dataclass
class TerminalRewardCfg:
    """Section 4: terminal rewards, added once when the episode ends for that reason (not dt-scaled)."""

    success: float = bounded(130.0)
    """Section 4: terminal reward on success."""
    collision: float = bounded(-15.0)
    """Section 4: terminal reward when the head or torso hits the capsule."""
    out_of_bounds: float = bounded(-15.0)
    """Section 4: terminal reward when the torso leaves the capsule."""
    overspeed: float = bounded(-10.0)
    """Section 4: terminal reward above v_max or w_max."""
    orientation_deviation: float = bounded(-15.0)
    """Section 4: terminal reward beyond theta_max."""
    time_out: float = bounded(-10.0)
    """Section 4: terminal reward at the episode's last step."""
    diverged: float = bounded(0.0)
    """Ours: a physics divergence is not the policy's fault, so no penalty by default."""


@dataclass
class TerminationCfg:
    """Section 3.1 terminations. The paper gives no angular-velocity thresholds: ours, see paper-map."""

    episode_length_steps: int = bounded(600, 1, 100_000)
    """Table 8: episode length."""
    ang_vel_min_radps: float = bounded(0.1, 0.0, open_lo=True)
    """Success threshold w_min of eq. (1) at the final curriculum level (ours; the curriculum relaxes it earlier)."""
    ang_vel_max_radps: float = bounded(3.14159, 0.0, open_lo=True)
    """Overspeed threshold w_max (ours): half a turn per second."""
    success_dwell_s: float = bounded(0.2, 0.0)
    """Eq. (1) must hold this long before success counts, so no level is won at t = 0 (ours); ||w|| is judged
    by its mean over this window."""
    bounds_margin_m: float = bounded(0.0, 0.0, 0.7)
    """Torso out of bounds when it leaves the capsule interior shrunk by this margin."""

    def check(self, prefix: str) -> None:
        if self.ang_vel_min_radps >= self.ang_vel_max_radps:
            raise ConfigError(
                f"config key '{prefix}.ang_vel_min_radps' must be below '{prefix}.ang_vel_max_radps'"
            )


@dataclass
class CurriculumCfg:
    """Tables 5-7, Algorithm 1. Level c has every range and threshold moved by (c - 1) steps, clipped."""

    enabled: bool = True
    """Run the curriculum (Algorithm 1); false holds `start_level`."""
    lin_vel_range_init_mps: tuple[float, float, float] = bounded((0.0, 0.02, 0.02), 0.0)
    """Table 5: start linear-velocity range (x, y, z) at level 1."""
    lin_vel_range_max_mps: tuple[float, float, float] = bounded((0.05, 0.2, 0.2), 0.0)
    """Table 5: its maximum."""
    lin_vel_range_step_mps: float = bounded(0.015, 0.0)
    """Table 5: its growth per level."""
    euler_range_init_deg: tuple[float, float, float] = bounded((5.0, 5.0, 5.0), 0.0, 180.0)
    """Table 5: start roll/pitch/yaw range at level 1."""
    euler_range_max_deg: tuple[float, float, float] = bounded((25.0, 25.0, 25.0), 0.0, 180.0)
    """Table 5: its maximum."""
    euler_range_step_deg: float = bounded(3.0, 0.0)
    """Table 5: its growth per level."""
    lin_vel_threshold_init_mps: tuple[float, float] = bounded((0.25, 5.0), 0.0)
    """[success v_min, overspeed v_max] at level 1 (Table 6)."""
    lin_vel_threshold_min_mps: tuple[float, float] = bounded((0.01, 1.0), 0.0)
    """Table 6: the floors of [v_min, v_max]."""
    lin_vel_threshold_step_mps: tuple[float, float] = bounded((0.03, 0.2), 0.0)
    """Table 6: their decrease per level."""
    attitude_threshold_init_deg: tuple[float, float] = bounded((12.0, 60.0), 0.0, 180.0)
    """[success theta_min, failure theta_max] at level 1 (Table 6)."""
    attitude_threshold_min_deg: tuple[float, float] = bounded((5.0, 30.0), 0.0, 180.0)
    """Table 6: the floors of [theta_min, theta_max]."""
    attitude_threshold_step_deg: tuple[float, float] = bounded((0.5, 2.0), 0.0)
    """Table 6: their decrease per level."""
    ang_vel_threshold_init_radps: float = bounded(0.5, 0.0, open_lo=True)
    """Ours: success w_min at level 1; it tightens by the step below per level down to terminations.ang_vel_min_radps,
    like the Table 6 thresholds, because exploration noise alone keeps |w| above 0.1 rad/s."""
    ang_vel_threshold_step_radps: float = bounded(0.02, 0.0)
    """Ours: decrease of the success w_min per level."""
    eta: tuple[float, float] = bounded((0.6, 0.6), 0.0, 1.0)
    """Algorithm 1: advance when mean per-step [lin-vel, orientation] reward >= eta * scale."""
    check_interval_steps: int = bounded(60, 1)
    """Policy steps between curriculum checks (ours; one rsl_rl iteration of 60 steps)."""
    min_episodes: int = bounded(16, 1)
    """Completed episodes needed before a check counts (ours)."""
    min_success_rate: float = bounded(0.0, 0.0, 1.0)
    """Ours, 0 = Algorithm 1 as written: also require this training success rate to advance (read from a
    `SuccessCohort`, the first episode each env starts at the level, not from the last-50 window)."""
    reward_gate: bool = True
    """Algorithm 1's test (mean per-step lin-vel and orientation rewards >= eta * mu). False (ours): advance on
    `min_success_rate` alone, for policies whose path to success costs orientation reward on the way (a brace)."""
    start_level: int = bounded(1, 1)
    """Curriculum level of the first episodes (1 = Algorithm 1)."""
    goal_distance_init_m: float = bounded(0.0, 0.0, 3.0)
    """Ours, read only by tasks with a goal (`traverse`): start-to-goal distance at level 1."""
    goal_distance_max_m: float = bounded(2.5, 0.0, 3.0)
    """Ours: its maximum (the traverse issue's 2.5 m at the final level)."""
    goal_distance_step_m: float = bounded(0.125, 0.0)
    """Ours: its growth per level, in the manner of Table 5 (0 to 2.5 m over the 20 steps to level 21)."""

    def check(self, prefix: str) -> None:
        pairs = [
            ("lin_vel_range_init_mps", "lin_vel_range_max_mps", 1),
            ("euler_range_init_deg", "euler_range_max_deg", 1),
            ("lin_vel_threshold_min_mps", "lin_vel_threshold_init_mps", 1),
            ("attitude_threshold_min_deg", "attitude_threshold_init_deg", 1),
        ]
        if self.goal_distance_init_m > self.goal_distance_max_m:
            raise ConfigError(f"config key '{prefix}.goal_distance_init_m' must not exceed "
                              f"'{prefix}.goal_distance_max_m'")
        for lo_key, hi_key, _ in pairs:
            lo, hi = getattr(self, lo_key), getattr(self, hi_key)
            if any(a > b for a, b in zip(lo, hi, strict=True)):
                raise ConfigError(f"config key '{prefix}.{lo_key}' must not exceed '{prefix}.{hi_key}'")
        if self.enabled and not self.reward_gate and self.min_success_rate <= 0.0:
            raise ConfigError(
                f"config key '{prefix}.reward_gate' is false, so '{prefix}.min_success_rate' must be in (0, 1] "
                f"(got {self.min_success_rate}): with neither test the level would rise at every check"
            )


@dataclass
class RandomizationCfg:
    """Table 4 reset ranges; linear velocity and Euler ranges come from the curriculum (Table 5)."""

    joint_pos_rad: float = bounded(0.1, 0.0, 1.0)
    """Table 4: joint positions at reset, nominal +- this."""
    base_pos_x_m: tuple[float, float] = bounded((-1.0, 1.0), -1.5, 1.5)
    """Table 4: torso x at reset (m, along the capsule)."""
    base_pos_yz_m: tuple[float, float] = bounded((-0.1, 0.05), -0.3, 0.3)
    """Table 4: torso y and z at reset (m)."""
    ang_vel_radps: float = bounded(0.05, 0.0, 5.0)
    """Table 4: base angular velocity at reset, +- this per axis."""
    max_resample: int = bounded(10, 0, 100)
    """Starts that touch the capsule are resampled this often, then fall back to the nominal pose."""
    tilt_axis: Literal["euler", "random"] = "euler"
    """The start tilt's axis: one Euler axis drawn per reset (Section 3.5), or (ours, a robustness condition) a
    uniformly random direction, by the same angle."""

    def check(self, prefix: str) -> None:
        check_ordered(self, prefix, ("base_pos_x_m", "base_pos_yz_m"))


@dataclass
class DomainCfg:
    """Ours (the paper randomizes only the start state, Table 4): model error drawn per world at every reset,
    always from the model's defaults (never from an earlier draw). A range of (1, 1), or 0, is off: the run is
    then bit for bit the run without it. Mass and centre of mass need the `rollout` backend; the rest runs on
    both."""

    mass_scale: tuple[float, float] = bounded((1.0, 1.0), 0.1, 10.0)
    """Every body's mass and inertia times one U[lo, hi] draw per world."""
    com_offset_m: float = bounded(0.0, 0.0, 0.2)
    """The torso's centre of mass moved by U[-x, x] along each of its axes (m)."""
    friction_scale: tuple[float, float] = bounded((1.0, 1.0), 0.0, 10.0)
    """Every geom's sliding friction times one draw per world (the brace holds by friction)."""
    kp_scale: tuple[float, float] = bounded((1.0, 1.0), 0.1, 10.0)
    """Every joint's PD stiffness kp times one draw per world."""
    kd_scale: tuple[float, float] = bounded((1.0, 1.0), 0.0, 10.0)
    """Every joint's PD damping kd times one draw per world."""
    torque_limit_scale: tuple[float, float] = bounded((1.0, 1.0), 0.05, 10.0)
    """Every actuator's torque limit times one draw per world."""
    action_delay_steps: tuple[int, int] = bounded((0, 0), 0, 10)
    """Policy steps (10 ms at 100 Hz) by which the joint targets lag the policy's action, U{lo, ..., hi} per world."""
    noise_joint_pos_rad: float = bounded(0.0, 0.0, 1.0)
    """U[-x, x] noise on the actor's joint positions (the critic reads clean values)."""
    noise_joint_vel_radps: float = bounded(0.0, 0.0, 10.0)
    """U[-x, x] noise on the actor's joint velocities."""
    noise_ang_vel_radps: float = bounded(0.0, 0.0, 1.0)
    """U[-x, x] noise on the actor's base angular velocity (a gyro's)."""
    noise_euler_rad: float = bounded(0.0, 0.0, 1.0)
    """U[-x, x] noise on the actor's base Euler angles."""
    noise_q_diff: float = bounded(0.0, 0.0, 1.0)
    """U[-x, x] noise on each component of the actor's relative orientation q_diff."""
    push_mps: tuple[float, float] = bounded((0.0, 0.0), 0.0, 5.0)
    """A velocity kick to the base once per episode, of size U[lo, hi] m/s in a random direction."""
    push_window_s: tuple[float, float] = bounded((0.0, 2.0), 0.0, 60.0)
    """When the kick comes: U[lo, hi] seconds into the episode."""

    def check(self, prefix: str) -> None:
        check_ordered(self, prefix, ("mass_scale", "friction_scale", "kp_scale", "kd_scale", "torque_limit_scale",
                                     "action_delay_steps", "push_mps", "push_window_s"))


@dataclass
class GoalCfg:
    """Ours, read only by tasks whose MDP declares a goal (`traverse`): a point on the capsule's long axis (x),
    the level's distance (env.curriculum.goal_distance_*) from the start, in a random direction along x."""

    x_limit_m: float = bounded(1.5, 0.0, 1.9)
    """Start and goal lie within +-x of the capsule's centre: the start is centred opposite the goal and keeps
    Table 4's x spread only as far as this allows."""
    radius_m: float = bounded(0.15, 0.0, open_lo=True)
    """Success also needs the base within this distance of the goal."""
    cruise_mps: float = bounded(0.3, 0.0, 1.0)
    """The approach speed that the `lin_vel_exp` row tracks far from the goal (below the final v_max of 1 m/s)."""
    approach_gain_per_s: float = bounded(0.6, 0.0)
    """Near the goal the tracked speed is this times the distance, so it falls to 0 at the goal."""


@dataclass
class EnvCfg:
    """The complete environment config of a task (its MDP terms and target: the task's folder)."""

    sim: SimCfg = field(default_factory=SimCfg)
    actions: ActionCfg = field(default_factory=ActionCfg)
    observations: ObservationCfg = field(default_factory=ObservationCfg)
    rewards: RewardCfg = field(default_factory=RewardCfg)
    terminal_rewards: TerminalRewardCfg = field(default_factory=TerminalRewardCfg)
    terminations: TerminationCfg = field(default_factory=TerminationCfg)
    curriculum: CurriculumCfg = field(default_factory=CurriculumCfg)
    randomization: RandomizationCfg = field(default_factory=RandomizationCfg)
    domain: DomainCfg = field(default_factory=DomainCfg)
    goal: GoalCfg = field(default_factory=GoalCfg)
    compile_mdp: bool = False
    """Compile the step's MDP maths with TorchInductor (ours; needs a C++ compiler, 15-30 s at start,
    cached on disk). Same maths as eager to float32 rounding, not bitwise; see env/fused.py."""
