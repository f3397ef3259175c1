"""Frames of a plan's MuJoCo replay: PNGs a person can look at, and a contact sheet.

``FrameRecorder`` is a ``frame_cb`` for ``planners.execute.execute_plan``: every ``every_s`` of
simulated time it renders the scene offscreen (``MUJOCO_GL=egl``) from a free camera that looks
at the target from behind and above the robot's shoulder. ``write`` saves ``frame_NNN.png`` and
``contact_sheet.png`` (the frames in a grid, each labelled with its time and plan phase).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planners.errors import PlanningError


@dataclass(frozen=True)
class FrameConfig:
    """Rendering settings.

    Attributes:
        every_s: simulated time between frames [s].
        size: (width, height) of a frame [px].
        azimuth, elevation: free-camera angles [deg] (MuJoCo convention: azimuth 0 looks along
            +x, the robot's forward direction; elevation < 0 looks down).
        distance: camera distance from the look-at point [m].
        columns: frames per row of the contact sheet.
        max_sheet_frames: frames on the contact sheet at most (evenly chosen, first and last kept).
    """

    every_s: float = 0.5
    size: tuple[int, int] = (400, 300)
    azimuth: float = -35.0
    elevation: float = -28.0
    distance: float = 1.5
    columns: int = 4
    max_sheet_frames: int = 12

    def __post_init__(self):
        if self.every_s <= 0 or min(self.size) < 16 or self.columns < 1:
            raise PlanningError(
                f"FrameConfig needs every_s > 0, a size of at least 16 px and columns >= 1 "
                f"(got every_s={self.every_s}, size={self.size}, columns={self.columns})."
            )


class FrameRecorder:
    """Collects frames of an execution (pass the instance as ``execute_plan(frame_cb=...)``).

    Args:
        look_at: (3,) world point the camera looks at [m] (e.g. midway between the robot's
            base and the target).
        phases: the plan's phases [(name, t_start [s], t_end [s])] for the labels, in plan time.
        config: rendering settings.
    """

    def __init__(
        self,
        look_at: np.ndarray,
        phases: list[tuple[str, float, float]] = (),
        config: FrameConfig = FrameConfig(),
    ):
        self.look_at = np.asarray(look_at, np.float64).reshape(3)
        self.phases, self.config = list(phases), config
        self.frames: list[tuple[float, np.ndarray]] = []  # (plan time [s], (H, W, 3) uint8)
        self._renderer = None
        self._camera = None
        self._next = 0.0

    def __call__(self, model, data, t: float) -> None:
        """``execute_plan``'s callback: ``t`` [s] is the time since the plan started (after
        the objects settled)."""
        if t + 1e-9 < self._next:
            return
        self._next = t + self.config.every_s
        self.frames.append((t, self._render(model, data)))

    def _render(self, model, data) -> np.ndarray:
        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        w, h = self.config.size
        if self._renderer is None:
            model.vis.global_.offwidth = max(model.vis.global_.offwidth, w)
            model.vis.global_.offheight = max(model.vis.global_.offheight, h)
            self._renderer = mujoco.Renderer(model, h, w)
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = self.look_at
            cam.azimuth, cam.elevation = self.config.azimuth, self.config.elevation
            cam.distance = self.config.distance
            self._camera = cam
        self._renderer.update_scene(data, self._camera)
        return self._renderer.render().copy()

    def phase_at(self, t: float) -> str:
        """The plan phase at plan time ``t`` [s] ("settle" before the plan, "hold" after)."""
        if t < 0:
            return "settle"
        for name, a, b in self.phases:
            if a <= t <= b:
                return name
        return "hold"

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write every frame as ``frame_NNN.png`` and the grid ``contact_sheet.png`` into
        ``out_dir``; returns the paths (the contact sheet last)."""
        import cv2

        if not self.frames:
            raise PlanningError("No frames were recorded: pass the recorder as frame_cb.")
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for i, (_, img) in enumerate(self.frames):
            p = out / f"frame_{i:03d}.png"
            cv2.imwrite(str(p), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
            paths.append(p)
        sheet = out / "contact_sheet.png"
        cv2.imwrite(str(sheet), cv2.cvtColor(self.contact_sheet(), cv2.COLOR_RGB2BGR))
        return [*paths, sheet]

    def contact_sheet(self) -> np.ndarray:
        """(rows * H, columns * W, 3) uint8: up to ``max_sheet_frames`` frames, evenly chosen,
        each labelled "t = ... s  <phase>"."""
        import cv2

        n, k = len(self.frames), min(len(self.frames), self.config.max_sheet_frames)
        pick = np.unique(np.round(np.linspace(0, n - 1, k)).astype(int))
        tiles = []
        for i in pick:
            t, img = self.frames[i]
            img = img.copy()
            text = f"t = {t:.1f} s  {self.phase_at(t)}"
            cv2.putText(img, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3)
            cv2.putText(img, text, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1)
            tiles.append(img)
        c = self.config.columns
        blank = np.zeros_like(tiles[0])
        tiles += [blank] * (-len(tiles) % c)
        rows = [np.hstack(tiles[r : r + c]) for r in range(0, len(tiles), c)]
        return np.vstack(rows)

    def close(self) -> None:
        """Free the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
