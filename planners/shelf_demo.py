"""A small shelf scene MJCF following the scene contract, for tests and examples.

Shelf open toward -x in front of a Panda at world (-0.55, 0, 0): boards, side walls and a back
wall as fixed ``env_NN`` box geoms; objects as free ``object_NN`` bodies with one convex mesh
collision part ``object_NN_c00`` (inline vertices) and a visual geom. No files needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from real2sim.reconstruction import object_name
from real2sim.sim.mjcf import option_xml


@dataclass(frozen=True)
class ShelfObject:
    """A box-shaped (or cylinder-shaped) object on a board.

    Attributes:
        xy: (2,) centre in the world [m]; z is the board top.
        size: (3,) full extents (x, y, z) [m]; a cylinder uses size[0] as diameter.
        shape: "box" or "cylinder" (both written as convex meshes).
        yaw: rotation about +z [rad].
    """

    xy: tuple[float, float]
    size: tuple[float, float, float]
    shape: str = "box"
    yaw: float = 0.0


SHELF_FRONT_X = -0.10
SHELF_DEPTH = 0.30
BOARD_TOPS = (0.15, 0.45)


def _mesh_vertices(o: ShelfObject) -> np.ndarray:
    sx, sy, sz = o.size
    if o.shape == "cylinder":
        a = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        ring = np.stack([sx / 2 * np.cos(a), sx / 2 * np.sin(a)], 1)
        v = np.vstack([np.c_[ring, np.full(16, -sz / 2)], np.c_[ring, np.full(16, sz / 2)]])
    else:
        v = np.array(
            [
                [x, y, z]
                for x in (-sx / 2, sx / 2)
                for y in (-sy / 2, sy / 2)
                for z in (-sz / 2, sz / 2)
            ]
        )
    return v


def default_objects() -> list[ShelfObject]:
    """Three objects on the lower board, one on the upper; object_01 is the middle one."""
    z = SHELF_FRONT_X + 0.12
    return [
        ShelfObject((z, -0.16), (0.06, 0.06, 0.16)),
        ShelfObject((z, 0.0), (0.05, 0.05, 0.14), "cylinder"),
        ShelfObject((z + 0.06, 0.14), (0.07, 0.05, 0.18), yaw=0.3),
        ShelfObject((z, 0.05), (0.05, 0.05, 0.12)),
    ]


def shelf_scene_xml(
    objects: list[ShelfObject] | None = None, board_of: list[int] | None = None
) -> str:
    """MJCF text of the demo shelf with ``objects`` (default ``default_objects()``).

    ``board_of[i]`` is the board index (0 lower, 1 upper) object i stands on (default: last on 1).
    """
    objects = default_objects() if objects is None else objects
    if board_of is None:
        board_of = [0] * (len(objects) - 1) + [1] if len(objects) > 3 else [0] * len(objects)
    x0, d, w, t = SHELF_FRONT_X, SHELF_DEPTH, 0.80, 0.02
    cx = x0 + d / 2
    boxes = []  # (pos, half)
    for top in BOARD_TOPS + (0.75 + t,):
        boxes.append(((cx, 0, top - t / 2), (d / 2, w / 2, t / 2)))
    boxes.append(((cx, -w / 2 - t / 2, 0.75 / 2), (d / 2, t / 2, 0.75 / 2)))
    boxes.append(((cx, w / 2 + t / 2, 0.75 / 2), (d / 2, t / 2, 0.75 / 2)))
    boxes.append(((x0 + d + t / 2, 0, 0.75 / 2), (t / 2, w / 2 + t, 0.75 / 2)))
    env = "\n".join(
        f'    <geom name="env_00_c{i:02d}" type="box" pos="{p[0]} {p[1]} {p[2]}" size="{h[0]} {h[1]} {h[2]}" '
        f'rgba="0.6 0.45 0.3 1" group="3"/>'
        for i, (p, h) in enumerate(boxes)
    )
    assets, bodies = [], []
    for i, o in enumerate(objects):
        n = object_name(i)
        v = _mesh_vertices(o)
        assets.append(
            f'  <mesh name="{n}_c00" vertex="{" ".join(f"{x:.5f}" for x in v.ravel())}"/>'
        )
        z = BOARD_TOPS[board_of[i]] + o.size[2] / 2 + 1e-4
        q = (np.cos(o.yaw / 2), 0, 0, np.sin(o.yaw / 2))
        bodies.append(
            f'  <body name="{n}" pos="{o.xy[0]} {o.xy[1]} {z}" quat="{q[0]:.6f} 0 0 {q[3]:.6f}">\n'
            f'    <freejoint name="{n}_joint"/>\n'
            f'    <inertial pos="0 0 0" mass="0.2" diaginertia="1e-4 1e-4 1e-4"/>\n'
            f'    <geom name="{n}_c00" type="mesh" mesh="{n}_c00" group="3" contype="1" conaffinity="1"/>\n'
            f'    <geom name="{n}_visual" type="mesh" mesh="{n}_c00" group="2" contype="0" conaffinity="0" '
            f'rgba="{0.2 + 0.2 * (i % 4)} 0.5 {0.9 - 0.2 * (i % 4)} 1"/>\n'
            f"  </body>"
        )
    return f"""<mujoco model="shelf_demo">
  <compiler angle="radian"/>
  {option_xml(0.002)}
  <visual><global offwidth="1280" offheight="960"/></visual>
  <asset>
{chr(10).join(assets)}
  </asset>
  <worldbody>
    <light pos="-1 0 2" dir="1 0 -1"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1" contype="0" conaffinity="0"/>
    <body name="env_00">
{env}
    </body>
{chr(10).join(bodies)}
  </worldbody>
</mujoco>
"""


def write_shelf_scene(
    path, objects: list[ShelfObject] | None = None, board_of: list[int] | None = None
):
    """Write ``shelf_scene_xml`` to ``path`` and return the path."""
    from pathlib import Path

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(shelf_scene_xml(objects, board_of))
    return p
