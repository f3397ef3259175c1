"""MuJoCo offscreen rendering with real pinhole intrinsics (OpenCV convention).

Two ways to get an OpenCV camera ``(K, T_wc, width, height)`` into MuJoCo:

* :func:`add_camera` writes it into an ``mujoco.MjSpec`` as a fixed camera with
  ``focal_pixel``/``principal_pixel``/``resolution``/``sensor_size`` (see shared/NOTES.md: the
  principal-pixel offset is ``(w/2 - cx, h/2 - cy)``, less half a pixel because MuJoCo centres
  pixels at half-integers, measured by rendering a sphere; axes ``R_mj = R_cv @ diag(1,-1,-1)``).
* :class:`PinholeCamera` needs no camera in the model: :class:`Renderer` overwrites the OpenGL
  camera frustum of the MuJoCo scene so pixel ``(u, v)`` (centre at integer coordinates) sees the
  ray ``K^-1 [u, v, 1]``. This is what :func:`render_model` uses on any compiled model.

Outputs (:class:`RenderResult`): ``rgb`` (H, W, 3) uint8; ``depth`` (H, W) float32 metres along the
optical axis, 0 where no geometry is hit; ``geom_id`` and ``body_id`` (H, W) int32, -1 = none.
Set ``MUJOCO_GL=egl`` for headless rendering; the model's ``<visual><global offwidth offheight>``
must be at least the image size (:func:`ensure_offscreen_size` sets it on a spec).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from real2sim.errors import InputError

_FLIP_YZ = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class PinholeCamera:
    """An OpenCV pinhole camera.

    Attributes:
        K: (3, 3) float64 intrinsics [px].
        T_wc: (4, 4) float64 camera-to-world (OpenCV axes: x right, y down, z forward), metres.
    """

    K: np.ndarray
    T_wc: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "K", np.asarray(self.K, np.float64).reshape(3, 3))
        object.__setattr__(self, "T_wc", np.asarray(self.T_wc, np.float64).reshape(4, 4))


@dataclass(frozen=True)
class RenderResult:
    """One rendered frame.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32, metres along the optical axis (z), 0 = no hit.
        geom_id: (H, W) int32 MuJoCo geom id per pixel, -1 = none.
        body_id: (H, W) int32 MuJoCo body id per pixel, -1 = none.
    """

    rgb: np.ndarray
    depth: np.ndarray
    geom_id: np.ndarray
    body_id: np.ndarray


def ensure_offscreen_size(spec: mujoco.MjSpec, width: int, height: int) -> None:
    """Grow the spec's offscreen framebuffer to at least ``width`` x ``height`` [px]."""
    g = spec.visual.global_
    g.offwidth = max(int(g.offwidth), int(width))
    g.offheight = max(int(g.offheight), int(height))


def mujoco_camera_quat(R_cv: np.ndarray) -> np.ndarray:
    """(3, 3) OpenCV camera-to-world rotation -> (4,) MuJoCo camera quaternion (w, x, y, z)."""
    R_mj = np.asarray(R_cv, np.float64) @ _FLIP_YZ
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R_mj.reshape(-1))
    return q


def add_camera(
    spec: mujoco.MjSpec, name: str, K: np.ndarray, T_wc: np.ndarray, width: int, height: int
):
    """Add a fixed camera with OpenCV intrinsics ``K`` [px] and pose ``T_wc`` to ``spec``.

    The camera is attached to the world body. The offscreen buffer is enlarged if needed.

    Returns:
        The new ``mujoco.MjsCamera``.
    """
    K = np.asarray(K, np.float64)
    T_wc = np.asarray(T_wc, np.float64)
    if K.shape != (3, 3) or T_wc.shape != (4, 4):
        raise InputError(
            f"add_camera({name!r}): K must be (3, 3) and T_wc (4, 4); got "
            f"{K.shape} and {T_wc.shape}."
        )
    if width <= 0 or height <= 0:
        raise InputError(
            f"add_camera({name!r}): width/height must be positive, got {width}x{height}."
        )
    cam = spec.worldbody.add_camera(name=name)
    cam.pos = T_wc[:3, 3].tolist()
    cam.quat = mujoco_camera_quat(T_wc[:3, :3]).tolist()
    cam.resolution = [int(width), int(height)]
    # Sensor size in "length units": 1 mm per pixel; only the ratio to focal_pixel matters.
    cam.sensor_size = [width * 1e-3, height * 1e-3]
    cam.focal_pixel = [float(K[0, 0]), float(K[1, 1])]
    # MuJoCo puts pixel centres at half-integers; OpenCV at integers: hence the extra 0.5.
    cam.principal_pixel = [width / 2.0 - float(K[0, 2]) - 0.5, height / 2.0 - float(K[1, 2]) - 0.5]
    ensure_offscreen_size(spec, width, height)
    return cam


def _set_gl_camera(
    scene: mujoco.MjvScene, cam: PinholeCamera, width: int, height: int, near: float, far: float
) -> None:
    """Overwrite both OpenGL cameras of ``scene`` with the OpenCV pinhole ``cam``."""
    K, T = cam.K, cam.T_wc
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    # Image edges are half a pixel outside the first/last pixel centres.
    left = near * (-0.5 - cx) / fx
    right = near * (width - 0.5 - cx) / fx
    top = near * (cy + 0.5) / fy  # OpenGL y is up = -y_cv
    bottom = -near * (height - 0.5 - cy) / fy
    for gl in (scene.camera[0], scene.camera[1]):
        gl.pos[:] = T[:3, 3]
        gl.forward[:] = T[:3, 2]
        gl.up[:] = -T[:3, 1]
        gl.frustum_center = 0.5 * (left + right)
        gl.frustum_width = 0.5 * (right - left)
        gl.frustum_bottom = bottom
        gl.frustum_top = top
        gl.frustum_near = near
        gl.frustum_far = far
        gl.orthographic = 0
    scene.enabletransform = 0


class Renderer:
    """Reusable offscreen renderer for one compiled model at one image size.

    Use as a context manager (``with Renderer(model, w, h) as r: r.render(data, cam)``) or call
    :meth:`close`. ``camera`` may be a model camera (name or id) or a :class:`PinholeCamera`.
    One lit pass gives RGB and depth together; one flat segmentation pass gives the ids.
    """

    def __init__(self, model: mujoco.MjModel, width: int, height: int, max_geom: int = 4000):
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise InputError(
                f"Renderer: image {width}x{height} exceeds the model's offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}; set "
                "<visual><global offwidth=.. offheight=../> (ensure_offscreen_size on a spec)."
            )
        self.model = model
        self.width = int(width)
        self.height = int(height)
        extent = float(model.stat.extent)
        self.near = float(model.vis.map.znear) * extent
        self.far = float(model.vis.map.zfar) * extent
        self._gl = mujoco.GLContext(self.width, self.height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self._opt = mujoco.MjvOption()
        self._camera = None

    # -- context management -------------------------------------------------------------------
    def close(self) -> None:
        if getattr(self, "_ctx", None) is not None:
            self._gl.make_current()
            self._ctx.free()
            self._ctx = None
            self._gl.free()
            self._gl = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- low level -----------------------------------------------------------------------------
    def _update(self, data: mujoco.MjData, camera) -> None:
        if self._ctx is None:
            raise RuntimeError("Renderer used after close().")
        self._gl.make_current()
        cam = mujoco.MjvCamera()
        if isinstance(camera, PinholeCamera):
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            mujoco.mjv_defaultFreeCamera(self.model, cam)
        else:
            cid = camera
            if isinstance(camera, str):
                cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if not 0 <= int(cid) < self.model.ncam:
                raise InputError(
                    f"Renderer: camera {camera!r} is not in the model (it has "
                    f"{self.model.ncam} cameras); pass a PinholeCamera instead."
                )
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = int(cid)
        mujoco.mjv_updateScene(
            self.model, data, self._opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene
        )
        self._camera = camera
        if isinstance(camera, PinholeCamera):
            _set_gl_camera(self._scene, camera, self.width, self.height, self.near, self.far)

    def _linear_depth(self, buf: np.ndarray) -> np.ndarray:
        """OpenGL depth buffer (zero-far mapping) -> metres along the optical axis."""
        zf, zn = np.float32(self.far), np.float32(self.near)
        c = np.float32(-0.5) * (-(zf + zn) / (zf - zn)) - np.float32(0.5)
        d = np.float32(-0.5) * (-(np.float32(2) * zf * zn) / (zf - zn))
        return (d / (buf.astype(np.float64) + c)).astype(np.float32)

    def _seg_lut(self) -> np.ndarray:
        """segid + 1 -> geom id (-1 for non-geoms) for the current scene."""
        n = self._scene.ngeom
        lut = np.full(n + 2, -1, np.int32)
        geom = int(mujoco.mjtObj.mjOBJ_GEOM)
        for i in range(n):
            g = self._scene.geoms[i]
            if g.segid >= 0 and g.objtype == geom:
                lut[g.segid + 1] = g.objid
        return lut

    def _seg_pass(self, rect: mujoco.MjrRect, lut: np.ndarray) -> np.ndarray:
        flags = self._scene.flags.copy()
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        self._scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(rect, self._scene, self._ctx)
            buf = np.empty((rect.height, rect.width, 3), np.uint8)
            mujoco.mjr_readPixels(buf, None, rect, self._ctx)
        finally:
            np.copyto(self._scene.flags, flags)
        ids = (
            buf[..., 0].astype(np.int64)
            + (buf[..., 1].astype(np.int64) << 8)
            + (buf[..., 2].astype(np.int64) << 16)
        )
        return np.flipud(lut[np.clip(ids, 0, len(lut) - 1)])

    # -- public --------------------------------------------------------------------------------
    def render(self, data: mujoco.MjData, camera) -> RenderResult:
        """Render RGB, depth and segmentation of ``data`` from ``camera``.

        Args:
            data: MjData with kinematics computed (``mj_forward`` or a step).
            camera: model camera name / id, or a :class:`PinholeCamera`.
        """
        self._update(data, camera)
        rect = mujoco.MjrRect(0, 0, self.width, self.height)
        mujoco.mjr_render(rect, self._scene, self._ctx)
        rgb = np.empty((self.height, self.width, 3), np.uint8)
        buf = np.empty((self.height, self.width), np.float32)
        mujoco.mjr_readPixels(rgb, buf, rect, self._ctx)
        rgb = np.ascontiguousarray(np.flipud(rgb))
        depth = np.ascontiguousarray(np.flipud(self._linear_depth(buf)))
        geom = np.ascontiguousarray(self._seg_pass(rect, self._seg_lut()))
        depth[(geom < 0) | ~np.isfinite(depth)] = 0.0
        body = np.where(geom >= 0, self.model.geom_bodyid[np.maximum(geom, 0)], -1)
        return RenderResult(rgb=rgb, depth=depth, geom_id=geom, body_id=body.astype(np.int32))

    def render_silhouettes(
        self,
        data: mujoco.MjData,
        camera,
        geom_groups: Sequence[Iterable[int]],
        boxes: Sequence | None = None,
    ) -> np.ndarray:
        """Amodal silhouettes: each set of geoms rendered alone (nothing else in the scene).

        Args:
            geom_groups: k sets of geom ids (e.g. the visual geoms of each object).
            boxes: optional k pixel boxes ``(u0, v0, u1, v1)`` (inclusive-exclusive) known to
                contain each group's silhouette (e.g. its projected bounding box); with a
                :class:`PinholeCamera` only that crop is rendered (same pixels, less work).

        Returns:
            (k, H, W) bool, pixel covered by the group when it is the only thing rendered.
        """
        self._update(data, camera)
        scene = self._scene
        n = scene.ngeom
        lut = self._seg_lut()
        geom_type = int(mujoco.mjtObj.mjOBJ_GEOM)
        objid = np.array(
            [scene.geoms[i].objid if scene.geoms[i].objtype == geom_type else -1 for i in range(n)]
        )
        saved = np.array([scene.geoms[i].pos for i in range(n)], np.float64).reshape(n, 3)
        # Hide a geom by moving it far behind the camera (clipped by the near plane).
        behind = np.asarray(scene.camera[0].pos) - 1e4 * np.asarray(scene.camera[0].forward)
        out = np.zeros((len(geom_groups), self.height, self.width), bool)
        full = (0, 0, self.width, self.height)
        try:
            for k, group in enumerate(geom_groups):
                keep = np.isin(objid, np.fromiter(group, int))
                if not keep.any():
                    continue
                for i in range(n):
                    scene.geoms[i].pos[:] = saved[i] if keep[i] else behind
                u0, v0, u1, v1 = full
                if boxes is not None and boxes[k] is not None and isinstance(camera, PinholeCamera):
                    u0, v0 = max(0, int(boxes[k][0])), max(0, int(boxes[k][1]))
                    u1, v1 = min(self.width, int(boxes[k][2])), min(self.height, int(boxes[k][3]))
                    if u1 <= u0 or v1 <= v0:
                        continue
                if (u0, v0, u1, v1) != full:
                    K = camera.K.copy()
                    K[0, 2] -= u0
                    K[1, 2] -= v0
                    _set_gl_camera(
                        scene, PinholeCamera(K, camera.T_wc), u1 - u0, v1 - v0, self.near, self.far
                    )
                rect = mujoco.MjrRect(0, 0, u1 - u0, v1 - v0)
                out[k, v0:v1, u0:u1] = self._seg_pass(rect, lut) >= 0
                if (u0, v0, u1, v1) != full:
                    _set_gl_camera(scene, camera, self.width, self.height, self.near, self.far)
        finally:
            for i in range(n):
                scene.geoms[i].pos[:] = saved[i]
        return out


def render_model(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    K: np.ndarray,
    T_wc: np.ndarray,
    width: int,
    height: int,
) -> RenderResult:
    """One-shot render of a compiled model from an OpenCV camera (no camera needed in the model).

    Opens and closes a GL context each call; use :class:`Renderer` for many frames.
    """
    with Renderer(model, width, height) as r:
        return r.render(data, PinholeCamera(K, T_wc))
