"""Hash what the main job and the backends write, to check that a refactor changes no output.

    python benchmarks/output_hashes.py --data /tmp/fixed-small --out /tmp/hashes_before.json
    ... refactor ...
    python benchmarks/output_hashes.py --data /tmp/fixed-small --out /tmp/hashes_after.json \
        --compare /tmp/hashes_before.json

For every view under ``--data`` (a folder of RGB-D views, e.g. the ``fixed-small`` spec's cache:
``real2sim eval --data fixed-small --cache DIR`` generates it) and the two shipped examples, it
runs ``real2sim scene`` (a subprocess, the installed CLI) and hashes each written file: the MJCF,
every asset, and the manifest without its ``timings_s``. The shipped examples also run with
``--samples 2 --robot panda --preview``. With ``--backends``, it also hashes the meshes every named
backend reconstructs from the view with its ground truth (ground truth in the observation, for the baselines that need it) (vertices rounded to 1e-9 m, faces) on the first ``--backend-views`` views.
``--compare`` prints every file whose hash differs and exits 1 if any does.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = [ROOT / "examples/data/table_example", ROOT / "examples/data/shelf_example"]


def _views(data: Path) -> list[Path]:
    return sorted(p.parent for p in data.rglob("camera.json"))


def _hash_bundle(out: Path) -> dict[str, str]:
    """{relative path: sha256} of every file written under ``out`` (manifest without timings)."""
    hashes = {}
    for f in sorted(out.rglob("*")):
        if not f.is_file():
            continue
        data = f.read_bytes()
        if f.suffix == ".json":
            m = json.loads(data)
            m.pop("timings_s", None)
            # the input path names the checkout (two checkouts compared side by side)
            data = json.dumps(m, sort_keys=True).replace(str(ROOT), "<ROOT>").encode()
        hashes[str(f.relative_to(out))] = hashlib.sha256(data).hexdigest()
    return hashes


def scene_hashes(view: Path, extra: list[str]) -> dict[str, str]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        cmd = [
            sys.executable,
            "-m",
            "real2sim.cli",
            "scene",
            str(view),
            "--out",
            str(out / "scene.xml"),
            *extra,
        ]
        cmd = [c.replace("{out}", str(out)) for c in cmd]
        r = subprocess.run(
            cmd, capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"}
        )
        if r.returncode:
            return {"error": f"rc {r.returncode}: {r.stderr.strip()[-400:]}"}
        return _hash_bundle(out)


def backend_hashes(view: Path, names: list[str]) -> dict[str, str]:
    import numpy as np

    try:
        from real2sim.backends import get_backend
    except ImportError:  # pragma: no cover - layouts before/after a refactor
        from real2sim.backends.registry import get_backend
    try:
        import real2sim.eval.baselines  # noqa: F401  (registers oracle, visible-only, ...)
    except ImportError:  # pragma: no cover - layouts where real2sim.backends registers them
        pass
    from real2sim.eval.dataset import load_synth_view

    obs = load_synth_view(view, view.name).observation_with_ground_truth()
    out = {}
    for name in names:
        try:
            recs = get_backend(name).reconstruct(obs, seed=0, samples=2)
        except Exception as e:  # noqa: BLE001 - recorded, compared like a hash
            out[name] = f"error {type(e).__name__}: {e}"[:300]
            continue
        h = hashlib.sha256()
        for r in recs:
            for part in [*r.environment, *r.objects]:
                h.update(part.name.encode())
                h.update(np.round(np.asarray(part.mesh.vertices), 9).tobytes())
                h.update(np.asarray(part.mesh.faces, np.int64).tobytes())
                for c in getattr(part, "collision", None) or []:
                    h.update(np.round(np.asarray(c.vertices), 9).tobytes())
            info = {k: v for k, v in r.info.items() if k != "timings"}  # seconds vary
            h.update(
                json.dumps(info, sort_keys=True, default=str).replace(str(ROOT), "<ROOT>").encode()
            )
        out[name] = h.hexdigest()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="folder of RGB-D views")
    ap.add_argument("--out", type=Path, required=True, help="JSON of hashes to write")
    ap.add_argument("--compare", type=Path, help="JSON of an earlier run to compare with")
    ap.add_argument("--backends", nargs="*", default=[], help="backends whose meshes to hash")
    ap.add_argument("--backend-views", type=int, default=6)
    ap.add_argument("--limit", type=int, default=None, help="first N views only")
    args = ap.parse_args(argv)

    views = _views(args.data)[: args.limit]
    res: dict[str, dict] = {}
    t0 = time.perf_counter()
    jobs = [(str(v.relative_to(args.data)), v, []) for v in views]
    jobs += [(f"example/{v.name}", v, []) for v in EXAMPLES]
    jobs += [
        (
            f"example/{v.name}+samples+robot",
            v,
            ["--samples", "2", "--robot", "panda", "--preview", "{out}/preview.png"],
        )
        for v in EXAMPLES
    ]
    for i, (key, view, extra) in enumerate(jobs):
        res[key] = scene_hashes(view, extra)
        print(
            f"[{i + 1}/{len(jobs)}] {key}: {len(res[key])} files "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
    for v in views[: args.backend_views] if args.backends else []:
        res[f"backends/{v.relative_to(args.data)}"] = backend_hashes(v, args.backends)
        print(f"backends {v.relative_to(args.data)} ({time.perf_counter() - t0:.0f} s)", flush=True)
    args.out.write_text(json.dumps(res, indent=1, sort_keys=True))
    if args.compare is None:
        return 0
    before = json.loads(args.compare.read_text())
    diff = []
    for key in sorted(set(before) | set(res)):
        a, b = before.get(key, {}), res.get(key, {})
        for f in sorted(set(a) | set(b)):
            if a.get(f) != b.get(f):
                diff.append(f"{key}/{f}: {a.get(f, 'missing')[:16]} -> {b.get(f, 'missing')[:16]}")
    n = sum(len(v) for v in res.values())
    print(f"{n} hashes compared, {len(diff)} differ")
    for d in diff:
        print("  " + d)
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
