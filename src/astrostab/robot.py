"""The robot astronaut and its capsule: model loading, names and index groups, resolved once.

Paper Section 3.2: 26 DOF, each arm shoulder 3 + elbow 2 + wrist 2, each leg hip 3 + knee 1 +
ankle 2. Everything on the step path uses the integer indices built here, never names.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

ASSETS = Path(__file__).parent / "assets"
SCENE_XML = ASSETS / "scene.xml"

SIDES = ("left", "right")
ARM_JOINTS = (
    "shoulder_pitch",
    "shoulder_roll",
    "shoulder_yaw",
    "elbow_pitch",
    "elbow_roll",
    "wrist_pitch",
    "wrist_roll",
)
LEG_JOINTS = ("hip_pitch", "hip_roll", "hip_yaw", "knee", "ankle_pitch", "ankle_roll")
JOINT_NAMES = tuple(
    [f"{s}_arm_{j}" for s in SIDES for j in ARM_JOINTS] + [f"{s}_leg_{j}" for s in SIDES for j in LEG_JOINTS]
)
NUM_JOINTS = 26
assert len(JOINT_NAMES) == NUM_JOINTS

POSTURES: dict[str, dict[str, float]] = {
    "nominal": {},
    "brace": {
        **{f"{s}_arm_shoulder_pitch": -2.7 for s in SIDES},
        "left_arm_shoulder_roll": 0.15,
        "right_arm_shoulder_roll": -0.15,
        **{f"{s}_arm_shoulder_yaw": 0.0 for s in SIDES},
        **{f"{s}_arm_elbow_pitch": -0.3 for s in SIDES},
        **{f"{s}_arm_elbow_roll": 0.0 for s in SIDES},
        **{f"{s}_arm_wrist_pitch": 0.0 for s in SIDES},
        **{f"{s}_leg_hip_pitch": 0.0 for s in SIDES},
        "left_leg_hip_roll": 0.05,
        "right_leg_hip_roll": -0.05,
        **{f"{s}_leg_hip_yaw": 0.0 for s in SIDES},
        **{f"{s}_leg_knee": 0.15 for s in SIDES},
        **{f"{s}_leg_ankle_pitch": 0.0 for s in SIDES},
    },
}
"""Named whole-body postures; joints not named stay at mid-range. `brace` wedges the robot between
floor and ceiling: a straight leg reaches 0.92 m below the torso origin (floor 0.9 m below the capsule
centre), the arms 0.65 m above shoulders 0.41 m up (ceiling at 0.9 m)."""

MIRROR_PERM = tuple(
    JOINT_NAMES.index(n.replace("left", "@").replace("right", "left").replace("@", "right")) for n in JOINT_NAMES
)
MIRROR_SIGN = tuple(-1.0 if n.endswith(("_roll", "_yaw")) else 1.0 for n in JOINT_NAMES)
"""The left-right mirror of a joint-space vector x is x[..., MIRROR_PERM] * MIRROR_SIGN: sides swapped, roll and
yaw joints negated. Exact for offsets of the brace (action space): the joint ranges and the brace are mirror images."""

LIMBS = ("left_hand", "right_hand", "left_foot", "right_foot")
"""The four contact limbs of Table 1 ("limb contact detection") and Table 2 ("limb large contact")."""

CAPSULE_INTERIOR_M = (4.0, 1.5, 1.8)
"""Paper Section 4: capsule interior L x W x H in metres, centred on the world origin."""


CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
"""MuJoCo's friction cones by the name `SimCfg.cone` gives them."""


def load_model(xml_path: str | Path = SCENE_XML, timestep_s: float | None = None,
               cone: str | None = None) -> mujoco.MjModel:
    """Compile the robot-plus-capsule scene; `timestep_s` overrides the 1 ms of the paper, `cone` the scene's
    friction cone (a name of `CONES`)."""
    path = Path(xml_path)
    if not path.is_file():
        raise FileNotFoundError(f"model file {path} does not exist")
    model = mujoco.MjModel.from_xml_path(str(path))
    if timestep_s is not None:
        model.opt.timestep = timestep_s
    if cone is not None:
        model.opt.cone = CONES[cone]
    return model


HOME_KEY = "home"
"""Keyframe that `export_xml` adds: `nominal_qpos` at rest, targets at mid-range (the env's start centre)."""


def export_xml(path: str | Path, timestep_s: float | None = None, cone: str | None = None) -> Path:
    """Write the complete robot-plus-capsule MJCF as one self-contained file (includes inlined).

    `timestep_s` overrides the 1 ms physics step and `cone` the friction cone (write those a policy was trained
    with). The file gets a keyframe `home`: the nominal pose (`nominal_qpos`), at rest, with the actuator targets
    at that pose, which touches nothing (the reference pose qpos0, all hinges at 0, puts both feet 2 cm into the
    floor).
    """
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    if timestep_s is not None:
        spec.option.timestep = timestep_s
    if cone is not None:
        spec.option.cone = CONES[cone]
    model = spec.compile()
    index = resolve_index(model)
    spec.add_key(name=HOME_KEY, qpos=nominal_qpos(model, index).tolist(), ctrl=index.joint_mid.tolist())
    spec.compile()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(spec.to_xml())
    tmp.replace(out)
    return out


@dataclass(frozen=True)
class RobotIndex:
    """Integer layout of the compiled model, resolved once at construction (no name look-ups per step).

    Slices index the MuJoCo full-physics state vector `[time, qpos, qvel, act]` and `sensordata`.
    """

    nq: int
    nv: int
    nu: int
    nstate: int
    nsensordata: int
    qpos: slice  # in the state vector
    qvel: slice  # in the state vector
    joint_lower: np.ndarray  # (26,) rad
    joint_upper: np.ndarray  # (26,) rad
    kp: np.ndarray  # (26,) N m / rad
    kd: np.ndarray  # (26,) N m s / rad
    torque_limit: np.ndarray  # (26,) N m
    elbow_ids: np.ndarray  # joint indices of the elbow flexion joints (Table 2 "joint tracking")
    knee_ids: np.ndarray  # joint indices of the knees (Table 2 "joint tracking")
    limb_found: np.ndarray  # (4,) sensordata index of each limb's contact flag
    limb_force: np.ndarray  # (4, 3) sensordata indices of each limb's net contact force
    limb_wall: np.ndarray  # (4,) sensordata index: each limb touches the capsule
    head_wall: int  # sensordata index: head touches the capsule
    torso_wall: np.ndarray  # sensordata indices: chest / pelvis touch the capsule
    robot_wall: int  # sensordata index: any robot geom touches the capsule
    torque: np.ndarray  # (26,) sensordata indices of actuator forces

    @property
    def joint_mid(self) -> np.ndarray:
        """Mid-range joint positions: the pose that action 0 commands under eq. (4)."""
        return 0.5 * (self.joint_lower + self.joint_upper)


def posture_targets(index: RobotIndex, name: str) -> np.ndarray:
    """(26,) joint positions of posture `name` (see POSTURES), clipped to the joint ranges."""
    if name not in POSTURES:
        raise ValueError(f"unknown posture '{name}'; known: {sorted(POSTURES)}")
    q = index.joint_mid.copy()
    for joint, value in POSTURES[name].items():
        q[JOINT_NAMES.index(joint)] = value
    return np.clip(q, index.joint_lower, index.joint_upper)


def _sensor_slice(model: mujoco.MjModel, name: str) -> np.ndarray:
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    if sid < 0:
        raise KeyError(f"sensor {name!r} is missing from the model")
    adr, dim = int(model.sensor_adr[sid]), int(model.sensor_dim[sid])
    return np.arange(adr, adr + dim)


def resolve_index(model: mujoco.MjModel) -> RobotIndex:
    """Check the model against the paper's layout and resolve every index the MDP needs."""
    joint_ids = []
    for name in JOINT_NAMES:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise KeyError(f"joint {name!r} is missing from the model")
        joint_ids.append(jid)
    qadr = model.jnt_qposadr[joint_ids] - 7
    if not np.array_equal(qadr, np.arange(NUM_JOINTS)) or model.nq != 7 + NUM_JOINTS:
        raise ValueError("model joints must follow astrostab.robot.JOINT_NAMES after one free joint")
    act_joint = model.actuator_trnid[:, 0]
    if model.nu != NUM_JOINTS or not np.array_equal(act_joint, joint_ids):
        raise ValueError("model needs one position actuator per joint, in JOINT_NAMES order")
    nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    limb = [_sensor_slice(model, f"{n}_contact") for n in LIMBS]
    return RobotIndex(
        nq=model.nq,
        nv=model.nv,
        nu=model.nu,
        nstate=nstate,
        nsensordata=model.nsensordata,
        qpos=slice(1, 1 + model.nq),
        qvel=slice(1 + model.nq, 1 + model.nq + model.nv),
        joint_lower=model.jnt_range[joint_ids, 0].copy(),
        joint_upper=model.jnt_range[joint_ids, 1].copy(),
        kp=model.actuator_gainprm[:, 0].copy(),
        kd=-model.actuator_biasprm[:, 2].copy(),
        torque_limit=model.actuator_forcerange[:, 1].copy(),
        elbow_ids=np.array([JOINT_NAMES.index(f"{s}_arm_elbow_pitch") for s in SIDES]),
        knee_ids=np.array([JOINT_NAMES.index(f"{s}_leg_knee") for s in SIDES]),
        limb_found=np.array([s[0] for s in limb]),
        limb_force=np.stack([s[1:4] for s in limb]),
        limb_wall=np.array([_sensor_slice(model, f"{n}_wall")[0] for n in LIMBS]),
        head_wall=int(_sensor_slice(model, "head_wall_contact")[0]),
        torso_wall=np.array(
            [_sensor_slice(model, "chest_wall_contact")[0], _sensor_slice(model, "pelvis_wall_contact")[0]]
        ),
        robot_wall=int(_sensor_slice(model, "robot_wall_contact")[0]),
        torque=np.concatenate([_sensor_slice(model, f"{n}_torque") for n in JOINT_NAMES]),
    )


def nominal_qpos(model: mujoco.MjModel, index: RobotIndex) -> np.ndarray:
    """Nominal configuration: base at its model position, upright, joints at mid-range."""
    qpos = model.qpos0.copy()
    qpos[7:] = index.joint_mid
    return qpos
