"""MuJoCo scenes of generated worlds, rendered headless: colour and metric depth in one pass.

MuJoCo is used only to draw: the robot moves by the paper's kinematics and collides with 2-D
footprints (`fusionnav.sim.robot`), so a scene holds no physics, just static geoms, one mocap
body carrying the camera and one per walking person. Rendering choices, all for speed on a
software renderer: shadows and multisampling off, floors as boxes (MuJoCo tessellates planes),
and one `mjr_render` whose colour and depth buffers are both read back (the depth buffer is
converted to metric z-depth exactly as `mujoco.Renderer` does).

One OpenGL context serves every scene in a process; each scene has its own MjrContext, freed
by `close()`.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from fusionnav.errors import UserError  # noqa: E402
from fusionnav.robot.kinematics import Pose  # noqa: E402
from fusionnav.sim.camera import CameraParams  # noqa: E402
from fusionnav.sim.geometry import Box  # noqa: E402

NEAR_M, FAR_M = 0.03, 60.0  # clipping planes; beyond FAR_M the depth reads as FAR_M
LAB_BACKDROP_HEIGHT_M = 2.6

_GL_CONTEXT = None


def _gl_context():
    """The process's one OpenGL context (created on first use)."""
    global _GL_CONTEXT
    if _GL_CONTEXT is None:
        try:
            _GL_CONTEXT = mujoco.GLContext(64, 64)
        except Exception as err:  # the GL backends raise assorted types
            raise UserError(
                f"cannot open an OpenGL context for MuJoCo with MUJOCO_GL={os.environ.get('MUJOCO_GL')} "
                f"({err}); install Mesa's EGL (libegl1) or set MUJOCO_GL=osmesa"
            ) from None
    return _GL_CONTEXT


def _v(values) -> str:
    return " ".join(f"{float(v):.5g}" for v in values)


def _geom_xml(geom, name: str | None = None) -> str:
    look = f'material="{geom.material}"' if geom.material else f'rgba="{_v(geom.rgba)}"'
    named = f'name="{name}" ' if name else ""
    return (
        f'<geom {named}type="{geom.type}" size="{_v(geom.size)}" pos="{_v(geom.pos)}" '
        f'euler="0 0 {geom.yaw:.6g}" {look}/>'
    )


def _box_xml(box: Box, height: float, material: str, z0: float = 0.0) -> str:
    return (
        f'<geom type="box" size="{box.half_x:.5g} {box.half_y:.5g} {height / 2:.5g}" '
        f'pos="{box.cx:.5g} {box.cy:.5g} {z0 + height / 2:.5g}" euler="0 0 {box.yaw:.6g}" material="{material}"/>'
    )


def scene_xml(world, camera: CameraParams) -> str:
    """The MJCF text of a world's scene."""
    look = world.appearance
    xmin, ymin, xmax, ymax = world.bounds(margin_m=1.0)
    cx, cy, hx, hy = (xmin + xmax) / 2, (ymin + ymax) / 2, (xmax - xmin) / 2, (ymax - ymin) / 2
    light = look.light_intensity
    if look.style == "office":
        textures = (
            f'<texture name="wall" type="2d" builtin="flat" rgb1="{_v(look.wall_rgb[0])}" mark="random" random="0.04" '
            f'markrgb="{_v(look.wall_rgb[1])}" width="128" height="128"/>'
            f'<texture name="floor" type="2d" builtin="checker" rgb1="{_v(look.floor_rgb[0])}" '
            f'rgb2="{_v(look.floor_rgb[1])}" width="64" height="64"/>'
            '<material name="wall" texture="wall" texrepeat="1 1" texuniform="true"/>'
            '<material name="floor" texture="floor" texrepeat="1.6 1.6" texuniform="true"/>'
        )
        ceiling_z = look.wall_height_m
        walls = [_box_xml(b, look.wall_height_m, "wall") for b in world.walls]
    else:
        textures = (
            f'<texture name="wall" type="2d" builtin="flat" rgb1="{_v(look.wall_rgb[0])}" mark="edge" '
            f'markrgb="0.15 0.15 0.15" width="64" height="64"/>'
            f'<texture name="floor" type="2d" builtin="gradient" rgb1="{_v(look.floor_rgb[0])}" '
            f'rgb2="{_v(look.floor_rgb[1])}" width="128" height="128"/>'
            f'<texture name="backdrop" type="2d" builtin="flat" rgb1="{_v(look.backdrop_rgb[0])}" mark="edge" '
            f'markrgb="{_v(look.backdrop_rgb[1])}" width="32" height="32"/>'
            '<material name="wall" texture="wall" texrepeat="1.5 1.5" texuniform="true"/>'
            f'<material name="counter" rgba="{_v(look.wall_rgb[1])} 1"/>'
            '<material name="floor" texture="floor" texrepeat="0.5 0.5" texuniform="true"/>'
            '<material name="backdrop" texture="backdrop" texrepeat="4 4" texuniform="true"/>'
        )
        ceiling_z = LAB_BACKDROP_HEIGHT_M
        walls = [_box_xml(b, look.wall_height_m, "wall") for b in world.walls]
        walls += [_box_xml(b, 0.03, "counter", z0=look.wall_height_m) for b in world.walls]
        walls += [_box_xml(b, LAB_BACKDROP_HEIGHT_M, "backdrop") for b in world.backdrop]
    obstacles = [_geom_xml(g) for o in world.obstacles for g in o.geoms]
    walkers = []
    for i, walker in enumerate(world.walkers):
        x, y = walker.position(0.0)
        parts = "".join(_geom_xml(g) for g in walker.geoms)
        walkers.append(
            f'<body name="walker{i}" mocap="true" pos="{x:.5g} {y:.5g} 0" euler="0 0 {walker.yaw:.6g}">{parts}</body>'
        )
    ambient = 0.3 + 0.25 * light
    return f"""<mujoco model="fusionnav-{world.family}-{world.seed}">
  <compiler angle="radian"/>
  <visual>
    <global offwidth="{camera.width}" offheight="{camera.height}"/>
    <quality shadowsize="0" offsamples="0" numslices="10" numstacks="5" numquads="1"/>
    <headlight ambient="{_v([ambient] * 3)}" diffuse="{_v([0.25 * light] * 3)}" specular="0 0 0"/>
  </visual>
  <default><geom contype="0" conaffinity="0"/></default>
  <asset>{textures}<material name="ceiling" rgba="{_v(look.ceiling_rgb)} 1"/></asset>
  <worldbody>
    <light directional="true" castshadow="false" pos="{cx:.5g} {cy:.5g} 5" dir="{_v(look.light_dir)}"
           diffuse="{_v([0.7 * light] * 3)}" specular="0.05 0.05 0.05"/>
    <geom type="box" size="{hx:.5g} {hy:.5g} 0.05" pos="{cx:.5g} {cy:.5g} -0.05" material="floor"/>
    <geom type="box" size="{hx:.5g} {hy:.5g} 0.05" pos="{cx:.5g} {cy:.5g} {ceiling_z + 0.05:.5g}" material="ceiling"/>
    {"".join(walls)}
    {"".join(obstacles)}
    {"".join(walkers)}
    <body name="camera" mocap="true"><camera name="d415" fovy="{camera.vertical_fov_deg:.6g}"/></body>
  </worldbody>
</mujoco>"""


def camera_quat(heading_rad: float, pitch_down_deg: float) -> np.ndarray:
    """MuJoCo quaternion of a camera (looking along its −z, y up) at a heading, pitched down."""
    pitch = math.radians(pitch_down_deg)
    c, s, cp, sp = math.cos(heading_rad), math.sin(heading_rad), math.cos(pitch), math.sin(pitch)
    # Columns: right = (s, -c, 0), up = (c sp, s sp, cp), back = -forward = (-c cp, -s cp, sp).
    matrix = np.array([s, c * sp, -c * cp, -c, s * sp, -s * cp, 0.0, cp, sp])
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, matrix)
    return quat


class SceneRenderer:
    """Renders one world from the robot's camera: `render(pose, time_s)` -> (colour, depth metres)."""

    def __init__(self, world, camera: CameraParams):
        self.world = world
        self.camera = camera
        self.model = mujoco.MjModel.from_xml_string(scene_xml(world, camera))
        extent = self.model.stat.extent
        self.model.vis.map.znear = NEAR_M / extent
        self.model.vis.map.zfar = FAR_M / extent
        self.data = mujoco.MjData(self.model)
        self._gl = _gl_context()
        self._gl.make_current()
        self._context = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_50.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(self.model, maxgeom=self.model.ngeom + 16)
        self._option = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = 0
        self._rect = mujoco.MjrRect(0, 0, camera.width, camera.height)
        self._rgb = np.empty((camera.height, camera.width, 3), dtype=np.uint8)
        self._zbuffer = np.empty((camera.height, camera.width), dtype=np.float32)
        self._camera_mocap = int(self.model.body("camera").mocapid[0])
        self._walker_mocap = [int(self.model.body(f"walker{i}").mocapid[0]) for i in range(len(world.walkers))]
        # Reversed-Z depth buffer -> metric z-depth, as mujoco.Renderer converts it.
        near, far = np.float32(NEAR_M), np.float32(FAR_M)
        self._c = np.float32(-0.5) * (-(far + near) / (far - near)) - np.float32(0.5)
        self._d = np.float32(-0.5) * (-(np.float32(2) * far * near) / (far - near))

    def place(self, pose: Pose, time_s: float = 0.0) -> None:
        """Put the camera on a robot at `pose` and the walkers where they are at `time_s` (in `self.data`)."""
        cam = self.camera
        x, y, theta = pose
        self.data.mocap_pos[self._camera_mocap] = (
            x + cam.forward_m * math.cos(theta),
            y + cam.forward_m * math.sin(theta),
            cam.height_m,
        )
        self.data.mocap_quat[self._camera_mocap] = camera_quat(theta, cam.pitch_down_deg)
        for walker, mocap in zip(self.world.walkers, self._walker_mocap):
            self.data.mocap_pos[mocap, :2] = walker.position(time_s)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def render(self, pose: Pose, time_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Colour (H, W, 3) uint8 RGB and z-depth (H, W) float32 metres from the camera on a robot at `pose`."""
        if self._context is None:
            raise RuntimeError("render called after close")
        self.place(pose, time_s)
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model, self.data, self._option, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._context)
        mujoco.mjr_readPixels(self._rgb, self._zbuffer, self._rect, self._context)
        color = self._rgb[::-1].copy()
        depth = self._d / (self._zbuffer[::-1] + self._c)
        return color, depth

    def close(self) -> None:
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:  # interpreter shutdown: the GL library may be gone already
            pass
