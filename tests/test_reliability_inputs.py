"""Catalogue of bad inputs, run through the installed ``real2sim`` command (docs/BAD_INPUTS.md).

Each case prepares one bad input and checks what the user sees: exit status 2, one ``error:``
line (no traceback) that names the offending file or flag and says what to do, and no output
left behind (the output folder is absent, or exactly as it was before the run).

Cases already covered by tests/test_io.py and tests/test_cli.py are listed in the catalogue with
those tests' names and are not repeated here. ``python tests/test_reliability_inputs.py``
prints the catalogue rows (message starts) for docs/BAD_INPUTS.md.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_capture import render_boxes, write_capture

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Case:
    """One bad input.

    Attributes:
        id: test id (also the catalogue row key).  group: input family for the catalogue.
        what: the bad input in words.  build: ``(case_dir, capture) -> (argv, out_dir, named)``
        where ``named`` is the file or flag the message must name.  expect: regex the message
        must match.  rc: expected exit status.
    """

    id: str
    group: str
    what: str
    build: object
    expect: str
    rc: int = 2
    xfail: str = ""


def _copy(base: Path, d: Path) -> Path:
    c = d / "in"
    shutil.copytree(base, c)
    return c


def _cam(c: Path, **kw) -> None:
    cam = json.loads((c / "camera.json").read_text())
    for k, v in kw.items():
        if v is None:
            cam.pop(k, None)
        else:
            cam[k] = v
    (c / "camera.json").write_text(json.dumps(cam))


def _cam_raw(c: Path, text: str | bytes) -> None:
    p = c / "camera.json"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())


def _scene(c: Path, d: Path, *extra) -> tuple[list, Path]:
    out = d / "out"
    return [
        "scene",
        "--backend",
        "geometric",
        str(c),
        "--out",
        str(out / "scene.xml"),
        *map(str, extra),
    ], out


# ---- builders: each returns (argv, output folder to check, the name the message must contain)


def folder(mutate, named="camera.json", extra=()):
    def build(d, base):
        c = _copy(base, d)
        n = mutate(c)
        argv, out = _scene(c, d, *extra)
        return argv, out, n or str(c / named)

    return build


def _zero_size_npy_depth(c):
    (c / "depth.png").unlink()
    np.save(c / "depth.npy", np.zeros((0, 0), np.float32))


def cam_edit(named="camera.json", **kw):
    return folder(lambda c: _cam(c, **kw), named)


def cam_text(text):
    return folder(lambda c: _cam_raw(c, text))


def npy_depth(arr_fn, allow_pickle=False):
    def mutate(c):
        (c / "depth.png").unlink()
        np.save(c / "depth.npy", arr_fn(), allow_pickle=allow_pickle)
        return str(c / "depth.npy")

    return folder(mutate)


def flags(*extra, named):
    def build(d, base):
        argv, out = _scene(base, d, *extra)
        return argv, out, named

    return build


def _bop(d: Path, entry_edit=None, top=None, drop_depth=False) -> Path:
    rgb, depth, K, T_wc, _ = render_boxes()
    s = d / "bop" / "000001"
    (s / "rgb").mkdir(parents=True)
    (s / "depth").mkdir()
    cv2.imwrite(str(s / "rgb" / "000012.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not drop_depth:
        cv2.imwrite(str(s / "depth" / "000012.png"), np.round(depth * 10000).astype(np.uint16))
    T_cw = np.linalg.inv(T_wc)
    e = {
        "cam_K": K.ravel().tolist(),
        "depth_scale": 0.1,
        "cam_R_w2c": T_cw[:3, :3].ravel().tolist(),
        "cam_t_w2c": (T_cw[:3, 3] * 1000).tolist(),
    }
    cams = {"12": e}
    if entry_edit:
        entry_edit(cams, e)
    (s / "scene_camera.json").write_text(top if top is not None else json.dumps(cams))
    return s


def bop(named="scene_camera.json", **kw):
    def build(d, base):
        s = _bop(d, **kw)
        out = d / "out"
        return (
            [
                "scene",
                "--backend",
                "geometric",
                str(s),
                "--frame",
                "12",
                "--out",
                str(out / "scene.xml"),
            ],
            out,
            str(s / named),
        )

    return build


def loose(color=True, depth=True, intr="144,144,79.5,59.5", scale=None, depth_name=None, named=""):
    def build(d, base):
        out = d / "out"
        argv = ["scene", "--backend", "geometric", "--out", str(out / "scene.xml")]
        dp = base / "depth.png"
        if depth_name:
            dp = d / depth_name
            dp.write_bytes((base / "depth.png").read_bytes())
        if color:
            argv += ["--color", str(base / "color.png") if color is True else str(d / color)]
        if depth:
            argv += ["--depth", str(dp)]
        if intr is not None:
            argv += ["--intrinsics", intr]
        if scale is not None:
            argv += ["--depth-scale", str(scale)]
        return argv, out, named.replace("{d}", str(d)).replace("{depth}", str(dp))

    return build


def out_case(prepare, named_fn, extra=()):
    """A bad ``--out``: ``prepare(case_dir) -> out_xml``."""

    def build(d, base):
        out_xml = prepare(d)
        return (
            ["scene", "--backend", "geometric", str(base), "--out", str(out_xml), *extra],
            out_xml.parent,
            named_fn(d),
        )

    return build


def _foreign_assets(d):
    (d / "proj" / "assets").mkdir(parents=True)
    (d / "proj" / "assets" / "mine.txt").write_text("precious")
    return d / "proj" / "scene.xml"


def _xml_is_dir(d):
    (d / "o" / "scene.xml" / "keep").mkdir(parents=True)
    return d / "o" / "scene.xml"


def _parent_is_file(d):
    (d / "afile").write_text("x")
    return d / "afile" / "sub" / "scene.xml"


def settle_case(prepare, *extra, named):
    def build(d, base):
        p = prepare(d)
        return ["settle", str(p), *extra], None, named.replace("{p}", str(p))

    return build


def _tiny_scene(d):
    """A valid one-box MJCF (no real2sim run needed)."""
    p = d / "tiny.xml"
    p.write_text(
        '<mujoco><worldbody><geom type="plane" size="1 1 .1"/><body pos="0 0 .1">'
        '<freejoint/><geom type="box" size=".05 .05 .05"/></body></worldbody></mujoco>'
    )
    return p


def synth(*extra, named, objects=None, n=1):
    def build(d, base):
        out = d / "synth"
        argv = [
            "synth",
            "--n",
            str(n),
            "--views",
            "1",
            "--resolution",
            "64x48",
            "--no-progress",
            "--workers",
            "1",
            "--out",
            str(out),
            *extra,
        ]
        if objects is not None:
            folder_ = d / "meshes"
            folder_.mkdir()
            objects(folder_)
            argv += ["--objects", str(folder_), "--mesh-fraction", "1"]
        return argv, out, named.replace("{d}", str(d))

    return build


def command(*argv, named, out=None, prepare=None):
    """Any subcommand: ``argv`` with ``{d}`` replaced by the case folder."""

    def build(d, base):
        if prepare:
            prepare(d, base)
        sub = [str(a).replace("{d}", str(d)).replace("{capture}", str(base)) for a in argv]
        o = Path(str(out).replace("{d}", str(d))) if out else None
        return sub, o, named.replace("{d}", str(d)).replace("{capture}", str(base))

    return build


def _tiny_scene_file(d, base=None):
    (d / "tiny.xml").write_text(
        '<mujoco><worldbody><body name="env_00"><geom name="env_00_c00" type="box" '
        'size=".3 .3 .02" pos="0 0 -.02"/></body><body name="object_00" pos="0 0 .05">'
        '<freejoint name="object_00_joint"/><geom name="object_00_c00" type="box" '
        'size=".03 .03 .05"/></body></worldbody></mujoco>'
    )
    (d / "afile").write_text("x")


def _empty_obj(f):
    (f / "empty.obj").write_text("")


def _cube(size):
    return np.array([[x, y, z] for x in (0, size) for y in (0, size) for z in (0, size)])


_MM = np.ones((4, 4))
_MM[:3, 3] = 1000.0  # translation column in millimetres

CASES = [
    # ---- RGB-D folder: images
    Case(
        "folder_empty",
        "RGB-D folder",
        "an empty folder",
        folder(lambda c: [p.unlink() for p in list(c.iterdir())] and None),
        r"^Camera file not found: .*camera\.json\. Write a camera\.json",
    ),
    Case(
        "input_is_a_file",
        "RGB-D folder",
        "the input path is a regular file",
        lambda d, base: (
            [
                "scene",
                "--backend",
                "geometric",
                str(base / "color.png"),
                "--out",
                str(d / "out/scene.xml"),
            ],
            d / "out",
            str(base / "color.png"),
        ),
        r"is neither an RGB-D folder .* nor a BOP scene",
    ),
    Case(
        "color_16bit",
        "RGB-D folder",
        "color.png is 16-bit",
        folder(
            lambda c: cv2.imwrite(str(c / "color.png"), np.ones((120, 160, 3), np.uint16)) and None,
            named="color.png",
        ),
        r"^Colour image .*color\.png is uint16, expected 8-bit\. Convert it",
    ),
    Case(
        "color_truncated",
        "RGB-D folder",
        "color.png cut to its first 300 bytes",
        folder(
            lambda c: (c / "color.png").write_bytes((c / "color.png").read_bytes()[:300]) and None,
            named="color.png",
        ),
        r"^Cannot read colour image .*color\.png: not a valid image file\. Re-export",
    ),
    Case(
        "color_zero_bytes",
        "RGB-D folder",
        "color.png is an empty file",
        folder(lambda c: (c / "color.png").write_bytes(b"") and None, named="color.png"),
        r"^Cannot read colour image .*color\.png",
    ),
    Case(
        "depth_png_truncated",
        "RGB-D folder",
        "depth.png cut to its first 300 bytes",
        folder(
            lambda c: (c / "depth.png").write_bytes((c / "depth.png").read_bytes()[:300]) and None,
            named="depth.png",
        ),
        r"^Cannot read depth image .*depth\.png: not a valid image file\. Re-export it as a "
        r"16-bit",
    ),
    Case(
        "depth_png_3_channels",
        "RGB-D folder",
        "depth.png is a 16-bit RGB image",
        folder(
            lambda c: (
                cv2.imwrite(str(c / "depth.png"), np.full((120, 160, 3), 5000, np.uint16)) and None
            ),
            named="depth.png",
        ),
        r"^Depth image .*depth\.png has 3 channels; expected a single-channel",
    ),
    Case(
        "depth_png_metres_as_uint16",
        "RGB-D folder",
        "depth.png holds metres (values 0-2) but depth_scale says 0.0001 m/unit",
        folder(
            lambda c: cv2.imwrite(str(c / "depth.png"), np.full((120, 160), 1, np.uint16)) and None,
            named="depth.png",
        ),
        r"^Depth .*depth\.png with depth_scale .* closer than any depth camera measures .*"
        r"depth_scale is probably too small",
    ),
    Case(
        "depth_npy_pickled",
        "RGB-D folder",
        "depth.npy is a pickled object array",
        npy_depth(lambda: np.array([{"a": 1}] * 4), allow_pickle=True),
        r"^Cannot read depth .*depth\.npy: Object arrays cannot be loaded .* Save it with "
        r"numpy\.save",
    ),
    Case(
        "depth_npy_3d",
        "RGB-D folder",
        "depth.npy has shape (H, W, 3)",
        npy_depth(lambda: np.ones((120, 160, 3), np.float32)),
        r"^Depth .*depth\.npy has shape \(120, 160, 3\) .* expected a 2-D",
    ),
    Case(
        "depth_npy_complex",
        "RGB-D folder",
        "depth.npy is complex-valued",
        npy_depth(lambda: np.ones((120, 160), np.complex64)),
        r"^Depth .*depth\.npy has shape .* dtype complex64; expected a 2-D numeric",
    ),
    Case(
        "depth_npy_negative",
        "RGB-D folder",
        "depth.npy holds negative metres",
        npy_depth(lambda: -np.ones((120, 160), np.float32)),
        r"^Depth .*depth\.npy contains negative values .* Depth must be >= 0",
    ),
    Case(
        "depth_npy_zero_size",
        "RGB-D folder",
        "depth.npy is a (0, 0) array",
        folder(_zero_size_npy_depth),
        r"camera\.json says 160x120 but depth\.npy is 0x0\. Fix width/height",
    ),
    Case(
        "depth_exr_unreadable",
        "RGB-D folder",
        "depth.exr given but this OpenCV has no OpenEXR codec",
        folder(
            lambda c: (
                (
                    (c / "depth.png").unlink(),
                    (c / "depth.exr").write_bytes(b"\x76\x2f\x31\x01" + bytes(64)),
                )
                and str(c / "depth.exr")
            )
        ),
        r"^Cannot read depth image .*depth\.exr: (this OpenCV build has no OpenEXR support\. "
        r"Save depth as depth\.npy|not a valid image file)",
    ),
    # ---- camera.json
    Case(
        "camera_json_list",
        "camera.json",
        "camera.json holds a JSON list",
        cam_text("[1, 2, 3]"),
        r"camera\.json must hold a JSON object, found list",
    ),
    Case(
        "camera_json_binary",
        "camera.json",
        "camera.json is binary (not UTF-8)",
        cam_text(bytes(range(128, 256))),
        r"^Cannot parse .*camera\.json: .* must be valid JSON",
    ),
    Case(
        "camera_json_deep_nesting",
        "camera.json",
        "camera.json nests 100000 lists",
        cam_text("[" * 100000),
        r"^Cannot parse .*camera\.json: .* must be valid JSON",
    ),
    Case(
        "camera_json_5000_digit_number",
        "camera.json",
        "fx is a 5000-digit integer",
        cam_text('{"fx": ' + "9" * 5000 + "}"),
        r"^Cannot parse .*camera\.json: .*digits",
    ),
    Case(
        "fx_string",
        "camera.json",
        'fx is "abc"',
        cam_edit(fx="abc"),
        r"camera\.json: 'fx' must be a number, got 'abc'",
    ),
    Case(
        "fx_400_digit_integer",
        "camera.json",
        "fx = 10**400 (no float can hold it)",
        cam_edit(fx=10**400),
        r"camera\.json: 'fx' must be a number",
    ),
    Case(
        "fx_nan",
        "camera.json",
        "fx is NaN",
        cam_edit(named="", fx=float("nan")),
        r"intrinsics contain NaN/inf \(fx=nan",
    ),
    Case(
        "fx_fy_disagree",
        "camera.json",
        "fy = 2.5 fx (non-square pixels)",
        cam_edit(named="", fy=360.0),
        r"differ by more than 50%.* Check the intrinsics",
    ),
    Case(
        "width_infinite",
        "camera.json",
        "width is 1e999 (inf)",
        cam_text('{"fx": 144, "fy": 144, "cx": 79.5, "cy": 59.5, "width": 1e999, "height": 120}'),
        r"camera\.json: 'width' must be a positive whole number of pixels, got inf",
    ),
    Case(
        "width_fractional",
        "camera.json",
        "width is 160.5",
        cam_edit(width=160.5),
        r"camera\.json: 'width' must be a positive whole number",
    ),
    Case(
        "height_zero",
        "camera.json",
        "height is 0",
        cam_edit(height=0),
        r"camera\.json: 'height' must be a positive whole number",
    ),
    Case(
        "depth_scale_negative",
        "camera.json",
        "depth_scale is -0.001",
        cam_edit(depth_scale=-0.001),
        r"camera\.json: depth_scale must be positive",
    ),
    Case(
        "depth_scale_huge",
        "camera.json",
        "depth_scale is 1e30 m per unit",
        cam_edit(named="depth.png", depth_scale=1e30),
        r"^depth_scale 1e\+30 for .*depth\.png is not a plausible number of metres per depth "
        r"unit",
    ),
    Case(
        "depth_scale_nan",
        "camera.json",
        "depth_scale is NaN",
        cam_edit(depth_scale=float("nan")),
        r"camera\.json: depth_scale must be positive",
    ),
    Case(
        "T_wc_3x3",
        "camera.json",
        "T_wc is a 3x3 matrix",
        cam_edit(named="", T_wc=np.eye(3).tolist()),
        r"T_wc must be 4x4 .*got shape \(3, 3\)",
    ),
    Case(
        "T_wc_nan",
        "camera.json",
        "T_wc contains NaN",
        cam_edit(named="", T_wc=[[float("nan")] * 4] * 4),
        r"T_wc contains NaN/inf",
    ),
    Case(
        "T_wc_strings",
        "camera.json",
        "T_wc is a string",
        cam_edit(named="", T_wc="identity"),
        r"T_wc must be a 4x4 array of numbers",
    ),
    Case(
        "T_wc_mirror",
        "camera.json",
        "T_wc has det -1 (a mirror, not a rotation)",
        cam_edit(named="", T_wc=np.diag([1.0, 1.0, -1.0, 1.0]).tolist()),
        r"T_wc is not a rigid transform .* det \+1",
    ),
    Case(
        "T_wc_millimetres",
        "camera.json",
        "T_wc translation in millimetres",
        folder(
            lambda c: (
                _cam(
                    c,
                    T_wc=(
                        np.array(json.loads((c / "camera.json").read_text())["T_wc"]) * _MM
                    ).tolist(),
                )
                or str(c)
            )
        ),
        r"observed points lie inside the workspace B .* check T_wc and the depth unit",
    ),
    # ---- workspace B
    Case(
        "B_size_zero",
        "workspace",
        "B size 0",
        cam_edit(named="", B={"center": [0, 0, 0.4], "size": 0}),
        r"workspace B size must be positive metres",
    ),
    Case(
        "B_size_50m",
        "workspace",
        "B size 50 m",
        cam_edit(named="", B={"center": [0, 0, 0.4], "size": 50}),
        r"\(<= 20\), got",
    ),
    Case(
        "B_center_nan",
        "workspace",
        "B center has NaN",
        cam_edit(named="", B={"center": [float("nan"), 0, 0.4], "size": 1}),
        r"workspace B center must be finite metres",
    ),
    Case(
        "B_center_two_numbers",
        "workspace",
        "B center has 2 numbers",
        cam_edit(named="", B={"center": [0, 0], "size": 1}),
        r"workspace B center must be 3 numbers and size 1 or 3 numbers",
    ),
    Case(
        "B_not_an_object",
        "workspace",
        'B is the string "cube"',
        cam_edit(named="", B="cube"),
        r'workspace B must be \{"center"',
    ),
    Case(
        "B_huge_integer",
        "workspace",
        "B center holds 10**400",
        cam_edit(named="", B={"center": [10**400, 0, 0], "size": 1}),
        r"workspace B center must be 3 numbers",
    ),
    # ---- BOP
    Case(
        "bop_depth_scale_string",
        "BOP",
        'depth_scale is "abc"',
        bop(entry_edit=lambda c, e: e.update(depth_scale="abc")),
        r"scene_camera\.json: 'depth_scale' must be a number, got 'abc'",
    ),
    Case(
        "bop_depth_scale_negative",
        "BOP",
        "depth_scale is -0.1",
        bop(entry_edit=lambda c, e: e.update(depth_scale=-0.1)),
        r"scene_camera\.json: frame 12 depth_scale must be positive millimetres",
    ),
    Case(
        "bop_cam_R_8_numbers",
        "BOP",
        "cam_R_w2c has 8 numbers",
        bop(entry_edit=lambda c, e: e.update(cam_R_w2c=[1] * 8)),
        r"scene_camera\.json: frame 12 cam_R_w2c must be 9 numbers",
    ),
    Case(
        "bop_cam_t_strings",
        "BOP",
        "cam_t_w2c is a string",
        bop(entry_edit=lambda c, e: e.update(cam_t_w2c="0 0 0")),
        r"frame 12 cam_R_w2c must be 9 numbers .* cam_t_w2c 3 numbers",
    ),
    Case(
        "bop_frame_entry_list",
        "BOP",
        "the frame's entry is a list",
        bop(entry_edit=lambda c, e: c.update({"12": [1, 2]})),
        r"scene_camera\.json: frame 12 must be an object with cam_K",
    ),
    Case(
        "bop_cam_K_short",
        "BOP",
        "cam_K has 6 numbers",
        bop(entry_edit=lambda c, e: e.update(cam_K=[1] * 6)),
        r"scene_camera\.json: frame 12 lacks a 9-number cam_K",
    ),
    Case(
        "bop_cam_K_zero",
        "BOP",
        "cam_K is all zeros",
        bop(named="", entry_edit=lambda c, e: e.update(cam_K=[0] * 9)),
        r"frame 12: focal lengths must be positive pixels",
    ),
    Case(
        "bop_depth_missing",
        "BOP",
        "depth/000012.png missing",
        bop(named="depth/000012.png", drop_depth=True),
        r"^Depth image not found: .*depth/000012\.png\. Provide depth\.png",
    ),
    Case(
        "bop_scene_camera_garbage",
        "BOP",
        "scene_camera.json is not JSON",
        bop(top="{'12': oops"),
        r"^Cannot parse .*scene_camera\.json",
    ),
    # ---- loose files
    Case(
        "loose_no_depth_flag",
        "loose files",
        "--color and --intrinsics without --depth",
        loose(depth=False, named="--depth"),
        r"^Give an input folder, or all of --color, --depth and --intrinsics",
    ),
    Case(
        "loose_depth_txt",
        "loose files",
        "--depth d.txt",
        loose(depth_name="d.txt", named="{depth}"),
        r"^Unsupported depth file .*d\.txt: use \.png \(16-bit\), \.npy or \.exr",
    ),
    Case(
        "loose_depth_scale_zero",
        "loose files",
        "--depth-scale 0",
        loose(scale=0, named="--depth-scale"),
        r"^--depth-scale must be positive",
    ),
    Case(
        "loose_depth_scale_nan",
        "loose files",
        "--depth-scale nan",
        loose(scale="nan", named="--depth-scale"),
        r"^--depth-scale must be positive",
    ),
    Case(
        "loose_intrinsics_nan",
        "loose files",
        "--intrinsics nan,nan,80,60",
        loose(intr="nan,nan,80,60", named=""),
        r"intrinsics contain NaN/inf",
    ),
    Case(
        "loose_color_missing",
        "loose files",
        "--color names a missing file",
        loose(color="nope.png", named="{d}/nope.png"),
        r"^Colour image not found: .*nope\.png\. Provide an 8-bit RGB",
    ),
    # ---- scene flags and --out
    Case(
        "samples_zero",
        "scene flags",
        "--samples 0",
        flags("--samples", "0", named="--samples"),
        r"^--samples must be >= 1, got 0",
    ),
    Case(
        "density_nan",
        "scene flags",
        "--density nan",
        flags("--density", "nan", named="--density"),
        r"^Densities must be positive finite kg/m\^3, got --density nan",
    ),
    Case(
        "density_override_malformed",
        "scene flags",
        "--density-override object_02",
        flags("--density-override", "object_02", named="--density-override"),
        r"^--density-override expects NAME=KG_M3, got 'object_02'",
    ),
    Case(
        "friction_inf",
        "scene flags",
        "--friction inf",
        flags("--friction", "inf", named="--friction"),
        r"^--friction must be a positive finite number, got inf",
    ),
    Case(
        "face_budget_zero",
        "scene flags",
        "--face-budget 0",
        flags("--face-budget", "0", named="--face-budget"),
        r"^--face-budget must be at least 4 faces per mesh, got 0",
    ),
    Case(
        "coacd_threshold_zero",
        "scene flags",
        "--coacd-threshold 0",
        flags("--coacd-threshold", "0", named="--coacd-threshold"),
        r"^--coacd-threshold must lie in \[0\.01, 1\]",
    ),
    Case(
        "coacd_max_hulls_zero",
        "scene flags",
        "--coacd-max-hulls 0",
        flags("--coacd-max-hulls", "0", named="--coacd-max-hulls"),
        r"^--coacd-max-hulls must be >= 1, or -1 for no limit",
    ),
    Case(
        "preview_not_png",
        "scene flags",
        "--preview p.txt",
        out_case(
            lambda d: d / "o" / "scene.xml", lambda d: "--preview", extra=("--preview", "p.txt")
        ),
        r"^--preview must name a \.png file",
    ),
    Case(
        "robot_unknown",
        "scene flags",
        "--robot nope",
        flags("--robot", "nope", named="nope"),
        r"^Unknown robot 'nope'\. Available robots",
    ),
    Case(
        "out_parent_is_a_file",
        "--out",
        "--out afile/sub/scene.xml where afile is a file",
        out_case(_parent_is_file, lambda d: str(d / "afile")),
        r"^Cannot write the output into .*: .*afile is a file, not a folder\. Choose another",
    ),
    Case(
        "out_has_foreign_assets",
        "--out",
        "--out folder already has a user's assets/",
        out_case(_foreign_assets, lambda d: str(d / "proj")),
        r"already holds \['assets'\], which no previous real2sim output there lists .* "
        r"refusing to overwrite",
    ),
    Case(
        "out_xml_is_a_folder",
        "--out",
        "--out o/scene.xml where scene.xml is a folder",
        out_case(_xml_is_dir, lambda d: "scene.xml"),
        r"already holds \['scene\.xml'\].* refusing to overwrite",
    ),
    # ---- settle
    Case(
        "settle_duration_nan",
        "settle",
        "settle --duration nan",
        settle_case(_tiny_scene, "--duration", "nan", named="--duration"),
        r"^--duration must be positive seconds",
    ),
    Case(
        "settle_not_mjcf",
        "settle",
        "settle a PNG file",
        settle_case(
            lambda d: (d / "x.xml").write_bytes(b"\x89PNG....") and d / "x.xml", named="{p}"
        ),
        r"^MuJoCo cannot load .*x\.xml",
    ),
    # ---- generator arguments (real2sim synth)
    Case(
        "synth_n_zero",
        "synth",
        "--n 0",
        synth(named="--n", n=0),
        r"^--n 0: expected a positive number of scenes",
    ),
    Case(
        "synth_layout_unknown",
        "synth",
        "--layout bogus",
        synth("--layout", "bogus", named="--layout"),
        r"^--layout 'bogus': expected one of \['table', 'shelf', 'container', 'mixed'\]",
    ),
    Case(
        "synth_min_above_max",
        "synth",
        "--min-objects 9 --max-objects 2",
        synth("--min-objects", "9", "--max-objects", "2", named="objects per scene"),
        r"^objects per scene 9\.\.2: expected 1 <= min <= max",
    ),
    Case(
        "synth_resolution_malformed",
        "synth",
        "--resolution abc (argparse)",
        synth("--resolution", "abc", named="--resolution"),
        r"argument --resolution: 'abc': expected WIDTHxHEIGHT, e\.g\. 640x480",
    ),
    Case(
        "synth_views_zero",
        "synth",
        "--views 0",
        synth("--views", "0", named="--views"),
        r"^--views 0: expected at least 1",
    ),
    Case(
        "synth_families_unknown",
        "synth",
        "--families bogus",
        synth("--families", "bogus", named="--families"),
        r"^--families: unknown or empty \['bogus'\]\. Available",
    ),
    Case(
        "synth_mesh_fraction",
        "synth",
        "--mesh-fraction 2",
        synth("--mesh-fraction", "2", named="--mesh-fraction"),
        r"^--mesh-fraction 2\.0: expected 0\.\.1",
    ),
    Case(
        "synth_shard_bad",
        "synth",
        "--shard 5/2",
        synth("--shard", "5/2", named="--shard"),
        r"^--shard '5/2': expected 0 <= i < n",
    ),
    Case(
        "synth_objects_missing",
        "synth",
        "--objects names a missing folder",
        synth("--objects", "/nonexistent/meshes", named="/nonexistent/meshes"),
        r"^--objects /nonexistent/meshes: not a folder",
    ),
    # ---- evaluation, planning, training
    Case(
        "eval_data_missing",
        "eval",
        "--data names a missing folder",
        command(
            "eval",
            "--data",
            "{d}/nodata",
            "--backend",
            "geometric",
            "--out",
            "{d}/res",
            named="{d}/nodata",
            out="{d}/res",
        ),
        r"^--data .*nodata: no such file or folder",
    ),
    Case(  # a plain RGB-D folder is a capture (evaluated without ground truth); bad intrinsics
        "eval_captures_bad_intrinsics",
        "eval",
        "--data is an RGB-D capture, --intrinsics malformed",
        command(
            "eval",
            "--data",
            "{capture}",
            "--captures",
            "--intrinsics",
            "600,600",
            "--backend",
            "geometric",
            "--out",
            "{d}/res",
            named="600,600",
            out="{d}/res",
        ),
        r"^--intrinsics must be four comma-separated numbers fx,fy,cx,cy",
    ),
    Case(
        "eval_backend_unknown",
        "eval",
        "--backend nope",
        command(
            "eval",
            "--data",
            "fixed-small",
            "--backend",
            "nope",
            "--out",
            "{d}/res",
            named="nope",
            out="{d}/res",
        ),
        r"^Unknown backend\(s\) \['nope'\]\. Available backends: \[",
    ),
    Case(
        "eval_samples_zero",
        "eval",
        "--samples 0",
        command(
            "eval",
            "--data",
            "fixed-small",
            "--backend",
            "geometric",
            "--samples",
            "0",
            "--out",
            "{d}/res",
            named="--samples",
            out="{d}/res",
        ),
        r"^--samples 0: expected K >= 1",
    ),
    Case(
        "plan_scene_missing",
        "plan",
        "scene path does not exist",
        command(
            "plan",
            "{d}/nothing",
            "--target",
            "object_00",
            "--out",
            "{d}/plan.json",
            named="{d}/nothing",
        ),
        r"is neither a scene MJCF file nor a scene folder",
    ),
    Case(
        "plan_target_unknown",
        "plan",
        "--target object_99 (not in the scene)",
        command(
            "plan",
            "{d}/tiny.xml",
            "--target",
            "object_99",
            "--out",
            "{d}/p/plan.json",
            named="object_99",
            out="{d}/p",
            prepare=_tiny_scene_file,
        ),
        r"^Unknown target 'object_99'\. Objects in this scene: \['object_00'\]",
    ),
    Case(
        "plan_planner_unknown",
        "plan",
        "--planner nope",
        command(
            "plan",
            "{d}/tiny.xml",
            "--target",
            "object_00",
            "--planner",
            "nope",
            "--out",
            "{d}/p/plan.json",
            named="nope",
            out="{d}/p",
            prepare=_tiny_scene_file,
        ),
        r"^Unknown planner 'nope'\. Available planners: \[",
    ),
    Case(
        "plan_out_parent_is_a_file",
        "plan",
        "--out afile/plan.json where afile is a file",
        command(
            "plan",
            "{d}/tiny.xml",
            "--target",
            "object_00",
            "--out",
            "{d}/afile/plan.json",
            named="afile",
            prepare=_tiny_scene_file,
        ),
        r"afile",
    ),
    Case(
        "train_data_missing",
        "train",
        "--data names a missing folder",
        command(
            "train",
            "--stage",
            "vae-occ",
            "--data",
            "{d}/nodata",
            "--out",
            "{d}/run",
            named="{d}/nodata",
            out="{d}/run",
        ),
        r"^Dataset directory .*nodata does not exist; generate one with `real2sim synth",
    ),
    Case(
        "train_data_not_synthetic",
        "train",
        "--data is a plain RGB-D folder",
        command(
            "train",
            "--stage",
            "vae-occ",
            "--data",
            "{capture}",
            "--out",
            "{d}/run",
            named="gt/view.json",
            out="{d}/run",
        ),
        r"gt/view\.json not found: is this a view folder written by `real2sim synth`",
    ),
    Case(
        "train_leaves_input_untouched",
        "train",
        "--data is a plain RGB-D folder: is the input folder left as it was?",
        command(
            "train",
            "--stage",
            "vae-occ",
            "--data",
            "{d}/data",
            "--out",
            "{d}/run",
            named="gt/view.json",
            out="{d}/data",
            prepare=lambda d, base: shutil.copytree(base, d / "data"),
        ),
        r"gt/view\.json not found",
    ),
    Case(
        "synth_objects_all_empty",
        "synth",
        "--objects folder whose only mesh is empty",
        synth(named="empty.obj", objects=_empty_obj),
        r"^--objects .*: 1 mesh file\(s\), none usable: \[\('empty\.obj', .*no triangles",
    ),
]


def _snapshot(p: Path | None):
    if p is None or not p.exists():
        return None
    return sorted(
        (str(f.relative_to(p)), f.stat().st_size if f.is_file() else -1) for f in p.rglob("*")
    )


def _command():
    exe = shutil.which("real2sim")
    return [exe] if exe else [sys.executable, "-m", "real2sim.cli"]


def run_case(case: Case, root: Path, base: Path) -> dict:
    d = root / case.id
    d.mkdir()
    argv, out, named = case.build(d, base)
    before = _snapshot(out)
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    p = subprocess.run(_command() + argv, capture_output=True, text=True, env=env, timeout=300)
    return {
        "rc": p.returncode,
        "stderr": p.stderr,
        "stdout": p.stdout,
        "named": named,
        "before": before,
        "after": _snapshot(out),
        "out": out,
        "argv": argv,
    }


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory):
    """Run every case once (4 at a time: each is a short-lived process waiting on imports)."""
    root = tmp_path_factory.mktemp("bad")
    base = write_capture(root / "capture")
    with ThreadPoolExecutor(4) as ex:
        futs = {c.id: ex.submit(run_case, c, root, base) for c in CASES}
    return {k: f.result() for k, f in futs.items()}


def error_line(stderr: str) -> str:
    """The ``error: ...`` message (the CLI prints exactly one)."""
    lines = [ln for ln in stderr.splitlines() if "error: " in ln]
    assert len(lines) >= 1, f"no 'error:' line in stderr:\n{stderr}"
    return lines[-1].split("error: ", 1)[1]


@pytest.mark.parametrize(
    "case",
    [
        pytest.param(c, marks=pytest.mark.xfail(strict=True, reason=c.xfail)) if c.xfail else c
        for c in CASES
    ],
    ids=[c.id for c in CASES],
)
def test_bad_input(case, outcomes):
    r = outcomes[case.id]
    assert "Traceback" not in r["stderr"], r["stderr"]
    assert r["rc"] == case.rc, f"exit {r['rc']}, expected {case.rc}:\n{r['stderr']}"
    msg = error_line(r["stderr"])
    assert re.search(case.expect, msg), f"message does not match {case.expect!r}:\n{msg}"
    assert r["named"] in msg, f"message does not name {r['named']!r}:\n{msg}"
    assert r["after"] == r["before"], f"output changed: {r['before']} -> {r['after']}"


def test_foreign_files_survive(outcomes):
    """A refused --out keeps the user's files byte for byte."""
    r = outcomes["out_has_foreign_assets"]
    assert (r["out"] / "assets" / "mine.txt").read_text() == "precious"
    assert (r["out"] / "scene.xml").exists() is False
    r = outcomes["out_xml_is_a_folder"]
    assert (r["out"] / "scene.xml" / "keep").is_dir()


def test_catalogue_lists_every_case():
    """docs/BAD_INPUTS.md has a row for every case here (and names its test)."""
    text = (ROOT / "docs" / "BAD_INPUTS.md").read_text()
    missing = [c.id for c in CASES if f"test_bad_input[{c.id}]" not in text]
    assert not missing, f"docs/BAD_INPUTS.md lacks rows for {missing}"


# ---- --objects meshes for the generator: bad ones are skipped and named, good ones repaired


def _write_mesh_zoo(folder: Path) -> None:
    import trimesh

    a = trimesh.creation.box((1, 1, 1))
    b = trimesh.creation.box((1, 1, 1))
    b.apply_translation((1, 1, 0))
    nm = trimesh.util.concatenate([a, b])  # two cubes sharing an edge, two faces removed
    nm.faces = nm.faces[:-2]
    nm.export(folder / "non_manifold.obj")
    trimesh.creation.box((80, 60, 120)).export(folder / "millimetres.obj")  # 8 x 6 x 12 cm in mm
    big = trimesh.creation.box((0.1, 0.1, 0.1)).subdivide_to_size(0.0015)
    big.export(folder / "huge.obj")
    (folder / "empty.obj").write_text("")
    (folder / "nan_vertices.obj").write_text(
        "v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    )
    (folder / "garbage.stl").write_bytes(np.random.default_rng(0).bytes(2000))


@pytest.mark.slow
def test_objects_folder_mesh_zoo(tmp_path):
    """Non-manifold, millimetre and 200k-face meshes are usable; empty, garbage and NaN-vertex
    meshes are skipped with a warning naming the file; the run still writes complete scenes."""
    import trimesh

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    _write_mesh_zoo(meshes)
    assert len(trimesh.load(meshes / "huge.obj").faces) > 100_000
    out = tmp_path / "synth"
    p = subprocess.run(
        _command()
        + [
            "synth",
            "--n",
            "2",
            "--views",
            "1",
            "--resolution",
            "64x48",
            "--objects",
            str(meshes),
            "--mesh-fraction",
            "1",
            "--no-progress",
            "--workers",
            "1",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert "Traceback" not in p.stderr, p.stderr
    man = json.loads(next(out.glob("synth_shard_*.json")).read_text())
    skipped = {s[0] for s in man["skipped_meshes"]}
    assert {"empty.obj", "garbage.stl"} <= skipped, man["skipped_meshes"]
    for name in ("empty.obj", "garbage.stl"):
        assert name in p.stderr
    assert not {"non_manifold.obj", "millimetres.obj", "huge.obj"} & skipped
    assert p.returncode in (0, 1), p.stderr
    for scene in out.glob("scene_*"):
        for m in (scene / "gt" / "meshes").glob("object_*.ply"):
            mesh = trimesh.load(m, process=False)
            assert mesh.is_watertight and mesh.extents.max() < 0.5, m


@pytest.mark.slow
def test_objects_nan_vertex_mesh_is_skipped_and_named(tmp_path):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    (meshes / "nan_vertices.obj").write_text(
        "v nan 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
    )
    p = subprocess.run(
        _command()
        + [
            "synth",
            "--n",
            "1",
            "--views",
            "1",
            "--resolution",
            "64x48",
            "--objects",
            str(meshes),
            "--mesh-fraction",
            "1",
            "--no-progress",
            "--workers",
            "1",
            "--out",
            str(tmp_path / "s"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 2 and "nan_vertices.obj" in p.stderr, p.stderr


# ---- checkpoints (coda_model): missing, truncated, wrong version, replaced weights


@pytest.fixture
def checkpoint(tmp_path):
    pytest.importorskip("safetensors")
    ckpt = pytest.importorskip("coda_model.checkpoint")
    import torch

    from coda_model.configs import get_config

    cfg = get_config("cpu")
    folder = ckpt.save_checkpoint(
        tmp_path / "vae-occ", "vae-occ", cfg, {"w": torch.arange(1000, dtype=torch.float32)}
    )
    return ckpt, folder


@pytest.mark.parametrize(
    "fault,expect",
    [
        ("missing_config", r"config\.json is missing; rebuild it with `real2sim train"),
        ("missing_weights", r"model\.safetensors are missing; rebuild it"),
        (
            "truncated_weights",
            r"model\.safetensors do not match the sha256 .*\(corrupt or replaced\)",
        ),
        ("truncated_unverified", r"model\.safetensors are unreadable"),
        ("truncated_config", r"config\.json is corrupt"),
        ("wrong_version", r"has format_version 99, expected 1"),
        ("wrong_kind", r"holds a 'vae-occ' model, expected 'occ'"),
    ],
)
def test_bad_checkpoint(checkpoint, fault, expect):
    ckpt, folder = checkpoint
    from real2sim.errors import Real2SimError

    kind, verify = "vae-occ", True
    w, c = folder / "model.safetensors", folder / "config.json"
    if fault == "missing_config":
        c.unlink()
    elif fault == "missing_weights":
        w.unlink()
    elif fault in ("truncated_weights", "truncated_unverified"):
        w.write_bytes(w.read_bytes()[:100])
        verify = fault == "truncated_weights"
    elif fault == "truncated_config":
        c.write_text(c.read_text()[:50])
    elif fault == "wrong_version":
        meta = json.loads(c.read_text())
        meta["format_version"] = 99
        c.write_text(json.dumps(meta))
    elif fault == "wrong_kind":
        kind = "occ"
    with pytest.raises(Real2SimError, match=expect) as ei:
        ckpt.load_checkpoint(folder, kind, verify=verify)
    assert str(folder) in str(ei.value)


def test_sample_with_missing_run_exits_2(tmp_path):
    """``real2sim sample`` on a run folder with no checkpoints."""
    pytest.importorskip("coda_model.cli")
    cap = write_capture(tmp_path / "cap")
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "real2sim.cli",
            "sample",
            "--run",
            str(tmp_path / "norun"),
            "--input",
            str(cap),
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert re.search(r"error: Checkpoint .*norun/.*config\.json is missing; rebuild it", p.stderr)
    assert not (tmp_path / "o").exists()


if __name__ == "__main__":  # print catalogue rows: | id | group | input | message start | exit |
    import tempfile

    with tempfile.TemporaryDirectory() as t:
        root = Path(t)
        base = write_capture(root / "capture")
        with ThreadPoolExecutor(4) as ex:
            res = list(ex.map(lambda c: (c, run_case(c, root, base)), CASES))
    for c, r in res:
        try:
            msg = error_line(r["stderr"])
        except AssertionError:
            msg = "(no error line) " + r["stderr"][-200:]
        msg = msg.replace(t, "…").replace("|", "\\|")
        msg = msg[:110] + ("…" if len(msg) > 110 else "")
        print(f"| {c.group} | {c.what} | `{msg}` | {r['rc']} | `test_bad_input[{c.id}]` |")
