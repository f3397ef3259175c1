"""Fuzz the input loaders: every exception must be a ``real2sim.errors.Real2SimError``.

Inputs are derived from valid captures (an RGB-D folder with depth.png, one with depth.npy, a BOP
scene, loose files) by one of these mutations, chosen per input from a seeded RNG:

* ``bytes``: bit flips, overwritten / inserted / deleted / duplicated byte runs, truncation,
  random bytes, an empty file; on any of color.png, depth.png, depth.npy, depth.exr,
  camera.json, scene_camera.json;
* ``png_header``: IHDR fields (size, bit depth, colour type) rewritten with a valid CRC, so the
  decoder gets past the checksum (image size capped by ``OPENCV_IO_MAX_IMAGE_PIXELS``);
* ``json``: camera.json / scene_camera.json values replaced by NaN, inf, huge or negative numbers,
  10**400, strings, lists of the wrong length, deep nesting, null; keys deleted or added;
* ``array``: depth and colour re-encoded with other shapes, dtypes (bool, complex, float16,
  int64, uint8, uint16) and values (NaN, inf, negative, all zero, millimetres, sparse);
* ``loose``: fuzzed ``--intrinsics`` strings and ``--depth-scale`` values.

Each input is loaded with ``real2sim.io.load_observation``. Accepted and rejected
(``Real2SimError``) inputs are counted; anything else is a crash: its files and traceback are
saved under ``--out/crash_NNNNN`` and the run exits 1. Input ``i`` of seed ``s`` is reproducible
alone with ``--seed s --only i``.

    python tests/fuzz/fuzz_loaders.py --count 10000            # the full run (~5-10 min)
    python tests/fuzz/fuzz_loaders.py --seed 3 --only 1234 -v  # replay one input
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import shutil
import struct
import sys
import tempfile
import time
import traceback
import zlib
from pathlib import Path

os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(1 << 24))  # before cv2 is imported
import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from synthetic_capture import render_boxes, write_capture

from real2sim.errors import Real2SimError
from real2sim.io import load_observation

DEEP = "<5000 nested lists>"  # replaced by the text itself after json.dumps
LAYOUTS = ("folder_png", "folder_npy", "folder_nopose", "bop", "loose")
INTERESTING = [
    0,
    -1,
    1,
    -0.0,
    1e-300,
    1e308,
    -1e308,
    float("nan"),
    float("inf"),
    float("-inf"),
    10**400,
    2**63,
    "",
    "abc",
    "1e3",
    None,
    True,
    False,
    [],
    {},
    [1, 2],
    [[1, 2], [3]],
    [[0] * 4] * 4,
    "\x00" * 10,
    "é" * 50,
]


def make_corpus(root: Path) -> dict[str, Path]:
    """Valid seed inputs of every layout under ``root``."""
    corpus = {
        "folder_png": write_capture(root / "folder_png"),
        "folder_npy": write_capture(root / "folder_npy", depth_format="npy"),
        "folder_nopose": write_capture(root / "folder_nopose", with_pose=False),
    }
    rgb, depth, K, T_wc, _ = render_boxes()
    bop = root / "bop" / "000001"
    (bop / "rgb").mkdir(parents=True)
    (bop / "depth").mkdir()
    cv2.imwrite(str(bop / "rgb" / "000003.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(bop / "depth" / "000003.png"), np.round(depth * 10000).astype(np.uint16))
    T_cw = np.linalg.inv(T_wc)
    (bop / "scene_camera.json").write_text(
        json.dumps(
            {
                "3": {
                    "cam_K": K.ravel().tolist(),
                    "depth_scale": 0.1,
                    "cam_R_w2c": T_cw[:3, :3].ravel().tolist(),
                    "cam_t_w2c": (T_cw[:3, 3] * 1000).tolist(),
                }
            }
        )
    )
    corpus["bop"] = bop
    corpus["loose"] = corpus["folder_png"]
    return corpus


# ---- mutations ----------------------------------------------------------------------------


def mutate_bytes(data: bytes, rng) -> bytes:
    b = bytearray(data)
    op = rng.integers(9)
    if op == 0 or not b:
        return bytes(rng.integers(0, 256, rng.integers(0, 4096), dtype=np.uint8))
    n = len(b)
    if op == 1:  # bit flips
        for _ in range(rng.integers(1, 16)):
            i = rng.integers(n)
            b[i] ^= 1 << rng.integers(8)
    elif op == 2:  # overwrite a run
        i = rng.integers(n)
        k = min(int(rng.integers(1, 64)), n - i)
        b[i : i + k] = rng.integers(0, 256, k, dtype=np.uint8).tobytes()
    elif op == 3:  # insert
        i = rng.integers(n + 1)
        b[i:i] = rng.integers(0, 256, rng.integers(1, 256), dtype=np.uint8).tobytes()
    elif op == 4:  # delete
        i = rng.integers(n)
        del b[i : i + int(rng.integers(1, 256))]
    elif op == 5:  # truncate
        b = b[: rng.integers(n)]
    elif op == 6:  # duplicate a run
        i = rng.integers(n)
        b[i:i] = b[i : i + int(rng.integers(1, 512))]
    elif op == 7:  # the header region only
        for _ in range(rng.integers(1, 6)):
            i = rng.integers(min(n, 128))
            b[i] = rng.integers(256)
    else:
        b = b""
    return bytes(b)


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def mutate_png_header(data: bytes, rng) -> bytes:
    """Rewrite IHDR (width, height, bit depth, colour type, ...) with a correct CRC."""
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return mutate_bytes(data, rng)
    w, h, depth, ctype, comp, filt, inter = struct.unpack(">IIBBBBB", data[16:29])
    choice = rng.integers(6)
    if choice == 0:
        w = int(rng.choice([0, 1, w + 1, w * 2, 2**31 - 1, 40000]))
    elif choice == 1:
        h = int(rng.choice([0, 1, h - 1, h * 3, 2**31 - 1, 40000]))
    elif choice == 2:
        depth = int(rng.choice([1, 2, 4, 8, 16, 7, 32]))
    elif choice == 3:
        ctype = int(rng.choice([0, 2, 3, 4, 6, 1, 5]))
    elif choice == 4:
        inter = int(rng.integers(0, 3))
    else:
        comp, filt = int(rng.integers(0, 2)), int(rng.integers(0, 2))
    ihdr = struct.pack(">IIBBBBB", w, h, depth, ctype, comp, filt, inter)
    return data[:8] + _png_chunk(b"IHDR", ihdr) + data[33:]


def _interesting(rng):
    v = INTERESTING[rng.integers(len(INTERESTING))]
    if rng.random() < 0.1:
        return DEEP if rng.random() < 0.5 else "x" * 100000
    return v


def mutate_json_text(text: str, rng) -> str:
    try:
        obj = json.loads(text)
    except ValueError:
        return text

    def visit(o, depth=0):
        if isinstance(o, dict):
            keys = list(o)
            if keys and rng.random() < 0.5:
                k = keys[rng.integers(len(keys))]
                r = rng.random()
                if r < 0.2:
                    del o[k]
                elif r < 0.7 or depth > 3:
                    o[k] = _interesting(rng)
                else:
                    visit(o[k], depth + 1)
            else:
                o[str(rng.choice(["fx", "B", "T_wc", "extra", "3", "depth_scale"]))] = _interesting(
                    rng
                )
        elif isinstance(o, list) and o:
            i = rng.integers(len(o))
            if isinstance(o[i], (list, dict)) and rng.random() < 0.6:
                visit(o[i], depth + 1)
            elif rng.random() < 0.3:
                o.pop(i)
            else:
                o[i] = _interesting(rng)

    for _ in range(rng.integers(1, 4)):
        visit(obj)
    if rng.random() < 0.1:
        obj = _interesting(rng)
    try:
        out = json.dumps(obj, allow_nan=True)
    except (ValueError, TypeError, RecursionError):
        return text
    return out.replace(json.dumps(DEEP), "[" * 5000 + "]" * 5000)


def random_depth(rng, h=120, w=160):
    kind = rng.integers(10)
    base = rng.uniform(0.3, 1.2, (h, w))
    if kind == 0:
        shape = tuple(int(x) for x in rng.integers(0, 200, rng.integers(0, 4)))
        return rng.uniform(-1, 2, shape).astype(rng.choice([np.float32, np.float64]))
    if kind == 1:
        return base.astype(rng.choice([np.bool_, np.complex64, np.float16, np.int64, np.uint8]))
    if kind == 2:
        d = base.copy()
        d[rng.random((h, w)) < rng.random()] = rng.choice([np.nan, np.inf, -1.0, 0.0, 1e30])
        return d.astype(np.float32)
    if kind == 3:
        return np.zeros((h, w), np.float32)
    if kind == 4:
        return (base * 1000).astype(np.float32)  # millimetres given as metres
    if kind == 5:
        d = np.zeros((h, w), np.float32)
        m = rng.random((h, w)) < rng.choice([1e-4, 1e-3, 1e-2])
        d[m] = base[m]
        return d
    if kind == 6:
        return base[:, :, None].astype(np.float32) * np.ones((1, 1, int(rng.integers(1, 5))))
    if kind == 7:
        return rng.uniform(0.3, 1.2, (int(rng.integers(1, 300)), int(rng.integers(1, 300)))).astype(
            np.float32
        )
    if kind == 8:
        return np.full((h, w), rng.choice([0.01, 0.05, 19.9, 25.0]), np.float32)
    return base.astype(np.float32)


def write_depth_png(path: Path, depth, rng) -> None:
    d = np.nan_to_num(np.real(depth).astype(np.float64), nan=0, posinf=0, neginf=0)
    if d.ndim not in (2, 3) or d.size == 0 or (d.ndim == 3 and d.shape[2] not in (1, 3, 4)):
        d = np.zeros((1, 1))
    dtype = rng.choice([np.uint16, np.uint8, np.uint16])
    scale = rng.choice([10000.0, 1000.0, 1.0])
    cv2.imwrite(str(path), np.clip(d * scale, 0, np.iinfo(dtype).max).astype(dtype))


def random_color(rng, h=120, w=160):
    kind = rng.integers(5)
    if kind == 0:
        return rng.integers(0, 65535, (h, w, 3)).astype(np.uint16)
    if kind == 1:
        return rng.integers(
            0, 255, (int(rng.integers(1, 200)), int(rng.integers(1, 200)), 3)
        ).astype(np.uint8)
    if kind == 2:
        return rng.integers(0, 255, (h, w)).astype(np.uint8)
    if kind == 3:
        return rng.integers(0, 255, (h, w, 4)).astype(np.uint8)
    return rng.integers(0, 255, (h, w, 3)).astype(np.uint8)


# ---- one input ----------------------------------------------------------------------------


def build_input(i: int, seed: int, corpus: dict, work: Path) -> tuple[dict, str]:
    """Write fuzzed input ``i`` under ``work``; return load_observation kwargs and a label."""
    rng = np.random.default_rng([seed, i])
    layout = LAYOUTS[rng.integers(len(LAYOUTS))]
    src = corpus[layout]
    if layout == "bop":
        dst = work / "bop" / "000001"
    else:
        dst = work / layout
    shutil.copytree(src, dst)
    if layout == "bop":
        files = {
            "json": dst / "scene_camera.json",
            "color": dst / "rgb" / "000003.png",
            "depth": dst / "depth" / "000003.png",
        }
        kwargs = {"path": dst, "frame": int(rng.choice([3, 3, 3, 0, -1, 10**12]))}
    else:
        depth_file = dst / ("depth.npy" if layout == "folder_npy" else "depth.png")
        files = {"json": dst / "camera.json", "color": dst / "color.png", "depth": depth_file}
        kwargs = {"path": dst}
    strategy = str(
        rng.choice(
            ["bytes", "bytes", "png_header", "json", "json", "array", "array", "exr"]
            + (["loose"] * 2 if layout == "loose" else [])
        )
    )
    target = str(rng.choice(list(files)))
    if strategy == "bytes":
        p = files[target]
        p.write_bytes(mutate_bytes(p.read_bytes(), rng))
    elif strategy == "png_header":
        target = str(rng.choice(["color", "depth"]))
        p = files[target]
        p.write_bytes(mutate_png_header(p.read_bytes(), rng))
    elif strategy == "json":
        target = "json"
        p = files["json"]
        p.write_text(mutate_json_text(p.read_text(), rng))
    elif strategy == "array":
        target = str(rng.choice(["color", "depth"]))
        if target == "color":
            cv2.imwrite(str(files["color"]), random_color(rng))
        else:
            d = random_depth(rng)
            p = files["depth"]
            if p.suffix == ".npy":
                np.save(p, d)
            else:
                write_depth_png(p, d, rng)
    elif strategy == "exr" and layout.startswith("folder"):
        target = "depth"
        files["depth"].unlink()
        exr = dst / "depth.exr"
        exr.write_bytes(mutate_bytes(b"\x76\x2f\x31\x01\x02\x00\x00\x00" + bytes(200), rng))
    if layout == "loose":
        intr = "144,144,79.5,59.5"
        scale = 0.0001
        if strategy == "loose" or rng.random() < 0.3:
            intr = str(
                rng.choice(
                    [
                        "144,144,79.5,59.5",
                        "1,2,3",
                        "a,b,c,d",
                        "nan,1,1,1",
                        "1e999,144,80,60",
                        "144,144,79.5,59.5,1",
                        "",
                        ",,,",
                        "-144,144,80,60",
                        "144;144;80;60",
                        "0x10,1,1,1",
                    ]
                )
            )
            scale = float(rng.choice([0.0001, 0.0, -1.0, float("nan"), float("inf"), 1e-12, 1.0]))
        return (
            {
                "color": files["color"],
                "depth": files["depth"],
                "intrinsics": intr,
                "depth_scale": scale,
            },
            f"{layout}/{strategy}/{target}",
        )
    return kwargs, f"{layout}/{strategy}/{target}"


def run_one(i: int, seed: int, corpus: dict, tmp: Path) -> tuple[str, str, str | None]:
    """Returns (label, outcome, traceback or None); outcome "accepted" or "rejected: <start>"."""
    work = tmp / f"in_{i}"
    work.mkdir()
    kwargs, label = build_input(i, seed, corpus, work)
    try:
        load_observation(**kwargs)
        return label, "accepted", None
    except Real2SimError as e:
        return label, "rejected: " + _message_kind(str(e)), None
    except RecursionError:  # still a crash; keep the traceback short
        return label, "crash", "RecursionError\n" + traceback.format_exc(limit=5)
    except Exception:  # noqa: BLE001 - the point of the harness
        return label, "crash", traceback.format_exc()


def _message_kind(msg: str) -> str:
    """A stable class of message for the summary (the words before the first path/number)."""
    words = []
    for w in msg.split():
        if "/" in w or any(c.isdigit() for c in w):
            if words:
                break
            continue
        words.append(w)
        if len(words) == 5:
            break
    return " ".join(words)


def run_fuzz(
    count: int,
    seed: int = 0,
    out: Path | None = None,
    only: int | None = None,
    verbose: bool = False,
    log=print,
) -> dict:
    """Run ``count`` inputs (or only input ``only``); returns the summary dict."""
    t0 = time.perf_counter()
    outcomes = collections.Counter()
    labels = collections.Counter()
    crashes = []
    with tempfile.TemporaryDirectory(prefix="r2s-fuzz-") as t:
        tmp = Path(t)
        corpus = make_corpus(tmp / "corpus")
        ids = [only] if only is not None else range(count)
        for n, i in enumerate(ids):
            label, outcome, tb = run_one(i, seed, corpus, tmp)
            outcomes["crash" if tb else outcome.split(":")[0]] += 1
            labels[outcome] += 1
            if verbose:
                log(f"{i}: {label}: {outcome}")
            if tb:
                crashes.append({"index": i, "label": label, "traceback": tb})
                log(f"CRASH input {i} ({label}):\n{tb}")
                if out is not None:
                    d = out / f"crash_{i:05d}"
                    shutil.rmtree(d, ignore_errors=True)
                    shutil.copytree(tmp / f"in_{i}", d)
                    (d / "traceback.txt").write_text(tb)
            shutil.rmtree(tmp / f"in_{i}", ignore_errors=True)
            if not verbose and (n + 1) % 1000 == 0:
                log(f"{n + 1} inputs, {dict(outcomes)}, {time.perf_counter() - t0:.0f} s")
    summary = {
        "inputs": len(ids),
        "seed": seed,
        "seconds": round(time.perf_counter() - t0, 1),
        "accepted": outcomes["accepted"],
        "rejected": outcomes["rejected"],
        "crashes": len(crashes),
        "crash_inputs": [c["index"] for c in crashes],
        "messages": dict(labels.most_common()),
    }
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", type=int, default=None, help="replay one input index")
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("fuzz_crashes"),
        help="where crashing inputs are saved (default ./fuzz_crashes)",
    )
    ap.add_argument("--json", type=Path, default=None, help="write the summary here")
    ap.add_argument("-v", "--verbose", action="store_true")
    args = ap.parse_args(argv)
    s = run_fuzz(args.count, args.seed, args.out, args.only, args.verbose)
    if args.json:
        args.json.write_text(json.dumps(s, indent=1))
    print(
        f"{s['inputs']} inputs in {s['seconds']} s: {s['accepted']} accepted, "
        f"{s['rejected']} rejected with a Real2SimError, {s['crashes']} crashes"
    )
    for m, k in list(s["messages"].items())[:40]:
        print(f"  {k:6d}  {m}")
    return 1 if s["crashes"] else 0


if __name__ == "__main__":
    sys.exit(main())
