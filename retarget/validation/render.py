"""PNG renders of a grasp scene, offscreen on the CPU (MuJoCo's renderer on OSMesa, ``MUJOCO_GL=osmesa``).

The camera looks at the midpoint of the object's centre of mass and the wrist, from a distance that fits both;
azimuth and elevation are fixed so that before/after renders of a grasp compare directly. They are measured in
the scene's gravity-aligned frame (:func:`~.mujoco_scene.gravity_frame`), so "up" in the image is against
gravity also when the world is a camera frame (MuJoCo's own free camera assumes world z up).
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "osmesa")  # must precede the first mujoco import to take effect

from pathlib import Path

import mujoco
import numpy as np
from mujoco import osmesa
from mujoco.rendering.classic import gl_context

from hands.fileio import atomic_write

from .mujoco_scene import GraspScene, SimulationError, gravity_frame


def _ensure_offscreen_backend() -> None:
    """Switch mujoco's renderer to OSMesa when mujoco was imported without MUJOCO_GL and there is no display
    (its GLFW default then fails); the Renderer looks the context class up at each construction."""
    if getattr(gl_context, "_MUJOCO_GL", "") in ("osmesa", "egl") or os.environ.get("DISPLAY"):
        return
    gl_context.GLContext = osmesa.GLContext


def camera_for(scene: GraspScene, azimuth: float = 135.0, elevation: float = -25.0) -> mujoco.MjvCamera:
    """A free camera framing the object and the hand's bodies near it (azimuth/elevation in degrees, in the
    gravity-aligned frame: :func:`render_image` turns it so)."""
    d = scene.data
    c = scene.object_com()
    bids = np.unique(scene.model.geom_bodyid[scene._hand_geom])
    P = d.xpos[bids]
    near = P[np.linalg.norm(P - c, axis=1) < 0.25]
    pts = np.vstack([near, c[None]]) if len(near) else c[None]
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = 0.5 * (pts.min(0) + pts.max(0))
    radius = max(0.5 * float(np.linalg.norm(pts.max(0) - pts.min(0))), scene.object.extent_m * 0.6, 0.05)
    cam.distance = 3.2 * radius
    cam.azimuth, cam.elevation = azimuth, elevation
    return cam


def render_image(scene: GraspScene, *, width: int | None = None, height: int | None = None,
                 camera: mujoco.MjvCamera | None = None, azimuth: float = 135.0,
                 elevation: float = -25.0) -> np.ndarray:
    """RGB image (height, width, 3) uint8 of the scene's current state (collision geoms shown for URDF hands,
    the MJCF's visual geoms for MJCF hands, the object's mesh when it has one). Without ``camera``: the
    :func:`camera_for` view at ``azimuth``/``elevation`` (degrees, gravity-aligned frame)."""
    width = width or scene.config.render_width
    height = height or scene.config.render_height
    mujoco.mj_forward(scene.model, scene.data)
    opt = mujoco.MjvOption()
    opt.geomgroup[:] = 0
    opt.geomgroup[0] = opt.geomgroup[2] = 1
    if scene.kind == "urdf":
        opt.geomgroup[1] = 1
    _ensure_offscreen_backend()
    try:
        renderer = mujoco.Renderer(scene.model, height=height, width=width)
    except Exception as exc:  # the GL backend fails in many ways without a display
        raise SimulationError(
            f"MuJoCo cannot open an offscreen GL context ({exc}); set MUJOCO_GL=osmesa before mujoco is "
            "imported and install Debian's libosmesa6"
        ) from None
    try:
        cam = camera or camera_for(scene, azimuth, elevation)
        renderer.update_scene(scene.data, camera=cam, scene_option=opt)
        if camera is None:
            _gravity_aligned_eyes(renderer.scene, cam, gravity_frame(scene.config.gravity_dir))
        return renderer.render().copy()
    finally:
        renderer.close()


def _gravity_aligned_eyes(scn: mujoco.MjvScene, cam: mujoco.MjvCamera, R_world_g: np.ndarray) -> None:
    """Re-aim the scene's GL cameras as the free camera ``cam`` would look if world z were the gravity frame's
    z_g: forward f_g = (cos e cos a, cos e sin a, sin e), eye = lookat − distance · R f_g, up ⟂ forward."""
    a, e = np.radians(cam.azimuth), np.radians(cam.elevation)
    f = R_world_g @ np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    up = R_world_g[:, 2] - (R_world_g[:, 2] @ f) * f
    up /= np.linalg.norm(up)
    eye = np.asarray(cam.lookat) - cam.distance * f
    for glcam in scn.camera:
        glcam.pos[:] = eye
        glcam.forward[:] = f
        glcam.up[:] = up


def render_png(scene: GraspScene, path: str | Path, **kwargs) -> Path:
    """Write :func:`render_image` of the current state to ``path`` (PNG); returns the path."""
    from PIL import Image  # deferred: PIL

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    image = Image.fromarray(render_image(scene, **kwargs))
    with atomic_write(path) as f:  # a full disk or Ctrl-C leaves the previous PNG, never half of one
        image.save(f, format="PNG")
    return path
