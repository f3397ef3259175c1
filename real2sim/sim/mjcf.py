"""MJCF as an XML tree: environment bodies fixed, objects free, convex collision parts.

Naming (docs/CONTRACTS.md): bodies ``env_NN`` (no joint) and ``object_NN`` (free joint
``object_NN_joint``); collision geoms ``<body>_cMM`` (group 3), visual geom ``<body>_visual``
(group 2, no contacts); mesh files ``assets/<geom>.obj``, except for collision parts that are
axis-aligned boxes, written as ``type="box"`` geoms with no file.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from real2sim.sim.config import ContactConfig  # also re-exported from here

#: the solver options of every scene written (and of the planning benchmark's ground truth):
#: implicit integration for stiff contacts and position servos, elliptic friction cones with a
#: high impedance ratio so that squeezed objects do not slip out of a gripper (MuJoCo's advice
#: for grasping; pyramidal cones let a held box slide out of the Panda's fingers)
SOLVER_OPTION = {"integrator": "implicitfast", "cone": "elliptic", "impratio": "10"}


def option_xml(timestep: float) -> str:
    """The ``<option>`` element of a scene with ``SOLVER_OPTION`` and gravity, as MJCF text."""
    attrs = " ".join(f'{k}="{v}"' for k, v in SOLVER_OPTION.items())
    return f'<option timestep="{timestep:g}" gravity="0 0 -9.81" {attrs}/>'


def _fmt(a) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(a))


def new_mjcf(
    model_name: str, meshdir: str = "assets", contact: ContactConfig | None = None
) -> ET.Element:
    """An empty scene: compiler, option, defaults, a light, and empty asset/worldbody
    (``contact``: friction and timestep, default ``ContactConfig()``)."""
    contact = contact or ContactConfig()
    root = ET.Element("mujoco", model=model_name)
    ET.SubElement(root, "compiler", angle="radian", meshdir=meshdir, autolimits="true")
    ET.SubElement(
        root,
        "option",
        timestep=f"{contact.timestep:g}",
        gravity="0 0 -9.81",
        **SOLVER_OPTION,
    )
    vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "global", offwidth="1920", offheight="1440")
    ET.SubElement(vis, "headlight", ambient="0.35 0.35 0.35", diffuse="0.5 0.5 0.5")
    default = ET.SubElement(root, "default")
    col = ET.SubElement(default, "default", {"class": "collision"})
    ET.SubElement(
        col,
        "geom",
        group="3",
        contype="1",
        conaffinity="1",
        friction=_fmt(contact.friction),
        condim="4",
        rgba="0.8 0.3 0.3 0.5",
    )
    visd = ET.SubElement(default, "default", {"class": "visual"})
    ET.SubElement(visd, "geom", group="2", contype="0", conaffinity="0", density="0")
    ET.SubElement(root, "asset")
    wb = ET.SubElement(root, "worldbody")
    ET.SubElement(
        wb,
        "light",
        name="sun",
        pos="0 0 3",
        dir="0 0 -1",
        directional="true",
        diffuse="0.6 0.6 0.6",
    )
    return root


def add_mesh_asset(root: ET.Element, name: str, file: str) -> None:
    ET.SubElement(root.find("asset"), "mesh", name=name, file=file)


def add_body(
    root: ET.Element,
    name: str,
    pos,
    collision_meshes: list[str],
    visual_mesh: str | None,
    rgba,
    free: bool,
    mass: float | None = None,
    inertia: np.ndarray | None = None,
    collision_boxes: list[tuple[str, np.ndarray]] = (),
) -> ET.Element:
    """Add a body under worldbody.

    Args:
        pos: (3,) body origin [m], world frame (objects: their centre of mass).
        collision_meshes: mesh asset names, one collision geom each (vertices in body frame).
        collision_boxes: (geom name, (2, 3) [min corner, max corner] [m], body frame) per
            box primitive collision geom, written after the meshes.
        free: add a free joint (objects) or not (environment).
        mass, inertia: explicit inertial [kg], (3, 3) [kg m^2] about the body origin.
    """
    body = ET.SubElement(root.find("worldbody"), "body", name=name, pos=_fmt(pos))
    if free:
        ET.SubElement(body, "freejoint", name=f"{name}_joint")
        I = np.asarray(inertia)
        ET.SubElement(
            body,
            "inertial",
            pos="0 0 0",
            mass=f"{mass:.9g}",
            fullinertia=_fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]),
        )
    for m in collision_meshes:
        ET.SubElement(body, "geom", {"name": m, "class": "collision", "type": "mesh", "mesh": m})
    for n, b in collision_boxes:
        lo, hi = np.asarray(b, np.float64)
        ET.SubElement(
            body,
            "geom",
            {
                "name": n,
                "class": "collision",
                "type": "box",
                "pos": _fmt((lo + hi) / 2),
                "size": _fmt((hi - lo) / 2),
            },
        )
    if visual_mesh is not None:
        ET.SubElement(
            body,
            "geom",
            {
                "name": f"{name}_visual",
                "class": "visual",
                "type": "mesh",
                "mesh": visual_mesh,
                "rgba": _fmt(rgba),
            },
        )
    return body


def add_anchor(root: ET.Element, body: str) -> None:
    """Hold free ``body`` at the pose it is written in: a weld equality ``<body>_anchor`` from
    the world to it (no ``relpose``: MuJoCo takes the offset of the reference configuration,
    qpos0). The body is ``body2``, so the weld point (``anchor``, in body2's frame) is its own
    origin, its centre of mass; with the world as body2 the point would be the world origin, and
    a light body a metre from it swung away on that lever (a 4 g shell 30 cm in 2 s). Stiff
    (``solref`` time constant two 2 ms steps instead of MuJoCo's 20 ms, under which a body
    pressed by a neighbour drifted 5-8 cm in 2 s). Released at run time by
    ``data.eq_active[model.equality("<body>_anchor").id] = 0``."""
    eq = root.find("equality")
    if eq is None:
        eq = ET.SubElement(root, "equality")
    ET.SubElement(eq, "weld", name=anchor_name(body), body1="world", body2=body, solref="0.004 1")


def anchor_name(body: str) -> str:
    """Name of the weld equality that anchors ``body`` (:func:`add_anchor`)."""
    return f"{body}_anchor"


def to_string(root: ET.Element) -> str:
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")
