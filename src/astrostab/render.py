"""Frames of the capsule and the robot (offscreen, headless with MUJOCO_GL=egl): camera, scene and overlay.

Used by the env's Gymnasium `render()` and by eval's videos. The env steps its worlds inside
`mujoco.rollout`, so nothing it holds is renderable; each frame copies one world's state into a private MjData
and runs mj_forward.

Camera: the scene's "track" camera sits inside the capsule and, with the near wall hidden, half of
its frame is the void behind that wall; when the robot drifts aft it ends up behind the aft wall.
The default "follow" is a level free camera outside the hidden right wall (wall_right, geom group 3),
square to the capsule's long axis, at the capsule's centre height and width, that slides along the long
axis with the robot's centre of mass (stopping where an end wall reaches the frame's edge). Its distance is
computed from the model's fovy so that the whole capsule height, floor and ceiling, stays in frame: every
wall the robot can brace against is in the picture. Any named model camera ("track", "side") or an
mujoco.MjvCamera can be passed instead.

Contacts: each pair of touching geoms (a hand on the ceiling, a foot on the floor) is marked by a disc at
its force-weighted contact point and an arrow of the force the pair exerts on the robot, CONTACT_ARROW_M_PER_N
long (a 100 N brace draws a 0.4 m arrow), both drawn over the frame: MuJoCo's own contact visuals
(mjVIS_CONTACTPOINT / mjVIS_CONTACTFORCE) point from the wall into the limb and are hidden inside it. The
forces are MuJoCo's own at the rendered state: `render_world` hands over the world's velocities and the
actuator forces the env's sensors recorded; `render` with positions alone draws those of a still pose
whose servos apply no force.
"""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from astrostab.robot import CAPSULE_INTERIOR_M

HIDDEN_GROUP = 3
"""Geom group of wall_right, the wall between the follow camera and the robot."""

FOLLOW_AZIMUTH_DEG = 90.0
"""The follow camera looks along +y: through the hidden wall_right (y = -W/2), square to the long axis x."""

FOLLOW_ELEVATION_DEG = 0.0
"""Level, at the capsule's centre height: floor and ceiling take equal, symmetric parts of the frame."""

CAPSULE_FILL = 0.9
"""Fraction of the frame height spanned by the capsule's nearest floor and ceiling edges (a margin remains)."""

CONTACT_ARROW_M_PER_N = 0.004
"""Length (in the scene) of a contact-force arrow per newton: a ~100 N brace draws a 0.4 m arrow."""

MIN_MARKED_FORCE_N = 1.0
"""Contact pairs pressing with less than this normal force (grazes, the first touch) are not marked."""

MARKER_RADIUS_FRACTION = 1 / 80
"""Radius of a contact disc as a fraction of the frame height: 6 px at 480 rows."""

ARROW_WIDTH_FRACTION = 1 / 160
"""Line width of a contact-force arrow as a fraction of the frame height: 3 px at 480 rows."""

ARROW_HEAD = 3.5
"""Length and half-width of an arrow head, in arrow line widths."""

MARKER_RGB = (255, 220, 0)
"""Contact discs: yellow, outlined in black, against the grey walls and the orange hands and feet."""

ARROW_RGB = (230, 20, 20)
"""Contact-force arrows: red."""

FONT_FRACTION = 1 / 24
"""Overlay text size as a fraction of the frame height: 20 px at 480 rows, legible on a 640 x 480 video."""

MIN_FONT_PX = 10
"""Smallest overlay text size, for thumbnails (TensorBoard's 320 x 240 training videos)."""
GOAL_RGBA = np.array([0.1, 0.9, 0.3, 0.35], dtype=np.float32)
"""The goal sphere of a task with a goal: translucent green, the success radius."""

OVERLAY_ALPHA = 170
"""Opacity (0-255) of the overlay's dark box: the text reads, and a contact under it still shows."""

LINE_SPACING = 1.25
"""Overlay line pitch in font sizes."""

OVERLAY_PAD = 1 / 3
"""Margin between the overlay's box and its text, in font sizes."""

WORLD_BODY = 0
"""MuJoCo's id of the world body, which owns the capsule's walls."""


def follow_distance(fovy_deg: float, fill: float = CAPSULE_FILL) -> float:
    """Metres from the capsule's centre plane at which the nearest floor and ceiling edges span `fill` of fovy."""
    _, width, height = CAPSULE_INTERIOR_M
    return width / 2 + (height / 2) / (math.tan(math.radians(fovy_deg) / 2) * fill)


def follow_camera(model: mujoco.MjModel, robot_x: float = 0.0, aspect: float = 4 / 3) -> mujoco.MjvCamera:
    """The default free camera: outside the hidden wall, level at mid-height, the capsule's height in frame."""
    length, width, _ = CAPSULE_INTERIOR_M
    fovy = float(model.vis.global_.fovy)
    distance = follow_distance(fovy)
    # half the capsule length the frame shows at the near (hidden) wall: keep the end walls at or past the edge
    half_seen = (distance - width / 2) * math.tan(math.radians(fovy) / 2) * aspect
    slack = max(0.0, length / 2 - half_seen)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = distance, FOLLOW_AZIMUTH_DEG, FOLLOW_ELEVATION_DEG
    cam.lookat[:] = (float(np.clip(robot_x, -slack, slack)), 0.0, 0.0)
    return cam


def scene_option() -> mujoco.MjvOption:
    """The near wall hidden: it would hide the robot from an outside camera."""
    opt = mujoco.MjvOption()
    opt.geomgroup[HIDDEN_GROUP] = 0
    return opt


def project(cam: mujoco.MjvGLCamera, points: np.ndarray, width: int, height: int) -> np.ndarray:
    """(k, 3) columns: pixel column, pixel row (from the top) and depth along the view of world points (k, 3),
    as mjr_render maps them through the scene's (averaged) OpenGL camera onto a width x height frame."""
    pos, fwd, up = (np.asarray(v, dtype=float) for v in (cam.pos, cam.forward, cam.up))
    right = np.cross(fwd, up)
    rel = np.atleast_2d(points) - pos
    depth = rel @ fwd
    scale = np.ones_like(depth) if cam.orthographic else cam.frustum_near / depth
    x, y = (rel @ right) * scale, (rel @ up) * scale
    half_h = 0.5 * (cam.frustum_top - cam.frustum_bottom)
    half_w = 0.5 * cam.frustum_width if cam.frustum_width else half_h * width / height  # as mjr_render
    col = (x - (cam.frustum_center - half_w)) / (2 * half_w) * width
    row = (cam.frustum_top - y) / (2 * half_h) * height
    return np.stack([col, row, depth], axis=-1)


def contact_pairs(model: mujoco.MjModel, data: mujoco.MjData) -> list[tuple[np.ndarray, np.ndarray]]:
    """(point, force on the robot) in the world frame for each pair of touching geoms, after mj_forward: the
    point is weighted by each contact's normal force; pairs pressing less than MIN_MARKED_FORCE_N are left out."""
    sums: dict[tuple[int, int], list] = {}
    local = np.zeros(6)
    for i in range(data.ncon):
        con = data.contact[i]
        mujoco.mj_contactForce(model, data, i, local)
        normal = float(local[0])
        if normal <= 0.0:
            continue
        # the frame's rows are the contact axes in world coordinates, the first the normal from geom1 to geom2;
        # the local force is the one geom1 exerts on geom2
        force = con.frame.reshape(3, 3).T @ local[:3]
        if model.geom_bodyid[con.geom2] == WORLD_BODY:  # geom2 is a wall: the robot is geom1
            force = -force
        acc = sums.setdefault((int(con.geom1), int(con.geom2)), [np.zeros(3), np.zeros(3), 0.0])
        acc[0] += normal * con.pos
        acc[1] += force
        acc[2] += normal
    return [(p / n, f) for p, f, n in sums.values() if n >= MIN_MARKED_FORCE_N]


def draw_contacts(frame: np.ndarray, cam: mujoco.MjvGLCamera, pairs: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Mark each contact pair over the frame: a disc at its point, an arrow of its force on the robot."""
    height, width = frame.shape[:2]
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    radius = max(2, round(height * MARKER_RADIUS_FRACTION))
    line = max(1, round(height * ARROW_WIDTH_FRACTION))
    for point, force in pairs:
        (c0, r0, d0), (c1, r1, d1) = project(cam, np.stack([point, point + CONTACT_ARROW_M_PER_N * force]),
                                             width, height)
        if d0 <= 0.0 or d1 <= 0.0:  # behind the camera
            continue
        tail, tip = np.array([c0, r0]), np.array([c1, r1])
        length = float(np.linalg.norm(tip - tail))
        if length > ARROW_HEAD * line:
            along = (tip - tail) / length
            across = np.array([-along[1], along[0]])
            base = tip - ARROW_HEAD * line * along
            draw.line([tuple(tail), tuple(base)], fill=ARROW_RGB, width=line)
            head = [tuple(tip), tuple(base + ARROW_HEAD * line * across), tuple(base - ARROW_HEAD * line * across)]
            draw.polygon(head, fill=ARROW_RGB)
        draw.ellipse((c0 - radius, r0 - radius, c0 + radius, r0 + radius), fill=MARKER_RGB, outline=(0, 0, 0),
                     width=max(1, line // 2))
    return np.asarray(img)


def overlay_font_px(height: int) -> int:
    """Overlay text size for a frame `height` rows high: it scales with the frame."""
    return max(MIN_FONT_PX, round(height * FONT_FRACTION))


def overlay(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """Draw the text lines top-left on a translucent dark box so they read on any background."""
    font_px = overlay_font_px(frame.shape[0])
    pad = round(font_px * OVERLAY_PAD)
    img = Image.fromarray(frame).convert("RGBA")
    layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    font = ImageFont.load_default(size=font_px)
    line_h = round(font_px * LINE_SPACING)
    width = max(draw.textbbox((0, 0), line, font=font)[2] for line in lines)
    draw.rectangle((0, 0, width + 2 * pad, line_h * len(lines) + 2 * pad), fill=(0, 0, 0, OVERLAY_ALPHA))
    for k, line in enumerate(lines):
        draw.text((pad, pad + k * line_h), line, fill=(255, 255, 255, 255), font=font)
    return np.asarray(Image.alpha_composite(img, layer).convert("RGB"))


class FrameMaker:
    """Renders world states of one env's model (`env.model`) with the chosen camera and the text overlay."""

    def __init__(self, env, width: int, height: int, camera: str | mujoco.MjvCamera, fast: bool):
        self.env = env
        self.model = copy.deepcopy(env.model)  # its framebuffer is resized below; the env's model stays as it is
        glob = self.model.vis.global_  # the offscreen framebuffer must hold the frame (the scene's is 1280 x 720)
        glob.offwidth, glob.offheight = max(glob.offwidth, width), max(glob.offheight, height)
        self.data = mujoco.MjData(self.model)
        self.renderer = mujoco.Renderer(self.model, height=height, width=width)
        if fast:  # shadow maps dominate on software OpenGL (llvmpipe): ~0.8 s -> ~0.03 s a frame
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self.option = scene_option()
        self.follow = camera == "follow"
        self.aspect = width / height
        self.camera = follow_camera(self.model, aspect=self.aspect) if self.follow else camera
        self.contacts = True  # mark the contact pairs (draw_contacts); False renders the bare scene
        self.torso = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "torso")
        # position actuators: force = kp (ctrl - q) - kv qdot, so ctrl follows from a recorded force
        joints = self.model.actuator_trnid[:, 0]
        self._act_qpos = self.model.jnt_qposadr[joints]
        self._act_dof = self.model.jnt_dofadr[joints]
        self._kp = self.model.actuator_gainprm[:, 0].copy()
        self._kv = -self.model.actuator_biasprm[:, 2].copy()

    def render(self, qpos: np.ndarray, lines: list[str], qvel: np.ndarray | None = None,
               actuator_force: np.ndarray | None = None, goal: np.ndarray | None = None) -> np.ndarray:
        """A frame at positions `qpos`; the contact forces drawn are those at velocities `qvel` (default still)
        under actuator forces `actuator_force` (default none: every servo's target is its joint's position);
        `goal` (world frame) is drawn as a translucent sphere of the success radius."""
        self.data.qpos[:] = qpos
        self.data.qvel[:] = 0.0 if qvel is None else qvel
        q = self.data.qpos[self._act_qpos]
        if actuator_force is None:
            self.data.ctrl[:] = q
        else:  # the target that makes the servo apply exactly the recorded (already clipped) force
            self.data.ctrl[:] = q + (actuator_force + self._kv * self.data.qvel[self._act_dof]) / self._kp
        mujoco.mj_forward(self.model, self.data)
        if self.follow:
            self.camera = follow_camera(self.model, float(self.data.subtree_com[self.torso][0]), self.aspect)
        self.renderer.update_scene(self.data, camera=self.camera, scene_option=self.option)
        if goal is not None:
            self._add_goal(goal)
        frame = self.renderer.render()
        if self.contacts:
            frame = draw_contacts(frame, self.gl_camera(), contact_pairs(self.model, self.data))
        return overlay(frame, lines) if lines else frame

    def _add_goal(self, goal: np.ndarray) -> None:
        scn = self.renderer.scene
        if scn.ngeom >= scn.maxgeom:
            return
        radius = float(self.env.cfg.goal.radius_m)
        mujoco.mjv_initGeom(scn.geoms[scn.ngeom], int(mujoco.mjtGeom.mjGEOM_SPHERE), np.array([radius, 0.0, 0.0]),
                            np.asarray(goal, dtype=np.float64), np.eye(3).ravel(), GOAL_RGBA)
        scn.ngeom += 1

    def gl_camera(self) -> mujoco.MjvGLCamera:
        """The OpenGL camera of the last rendered frame, as mjr_render uses it (the two eyes averaged)."""
        cams = self.renderer.scene.camera
        return mujoco.mjv_averageCamera(cams[0], cams[1])

    def world_state(self, world: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and recorded actuator forces of the env's world `world` (copies, on the CPU)."""
        sim = self.env.sim
        qpos = sim.qpos[world].cpu().numpy().copy()
        qvel = sim.qvel[world].cpu().numpy().copy()
        force = sim.sensordata[world].cpu().numpy()[self.env.index.torque].copy()
        return qpos, qvel, force

    def render_world(self, lines: list[str], world: int = 0) -> np.ndarray:
        """A frame of the env's world `world` as it stands, contact forces included."""
        qpos, qvel, force = self.world_state(world)
        return self.render(qpos, lines, qvel, force)

    def close(self) -> None:
        self.renderer.close()
