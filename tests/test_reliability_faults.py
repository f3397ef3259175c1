"""Faults: killed mid-write, concurrent writers, resume after a kill.

The invariant checked after every fault (:func:`check_output`): if ``scene.xml`` exists, it is one
complete output, the previous one or the new one, never a mix: its manifest's input is that
output's, its XML and asset names equal that output's reference run, the visible entries are
exactly the manifest's ``files``, and MuJoCo loads it. If it does not exist, no other MJCF is
visible either. A later run then succeeds and leaves no temporary entry behind.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import multiprocessing as mp
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from synthetic_capture import DEFAULT_BOXES, write_capture

HERE = Path(__file__).parent
CHILD = [sys.executable, str(HERE / "reliability_child.py")]
BOXES_B = (((0.02, -0.05, 0.05), (0.07, 0.07, 0.10)), ((-0.12, 0.10, 0.03), (0.05, 0.08, 0.06)))


def _cli():
    exe = shutil.which("real2sim")
    return [exe] if exe else [sys.executable, "-m", "real2sim.cli"]


def _scene(capture: Path, out: Path, *extra: str) -> list[str]:
    """``real2sim scene`` arguments writing ``out/scene.xml`` from ``capture``, with the fast
    geometric backend (these tests are about the output transaction, not the backend)."""
    return [
        "scene",
        "--backend",
        "geometric",
        str(capture),
        "--out",
        str(out / "scene.xml"),
        *extra,
    ]


def visible(d: Path) -> list[str]:
    return sorted(e for e in os.listdir(d) if not e.startswith(".")) if d.exists() else []


def hidden(d: Path) -> list[str]:
    return sorted(e for e in os.listdir(d) if e.startswith(".")) if d.exists() else []


def snapshot(out_dir: Path) -> dict:
    """What identifies a complete output: source, XML text, asset names."""
    man = json.loads((out_dir / "scene.json").read_text())
    return {
        "source": man["input"]["source"],
        "xml": (out_dir / "scene.xml").read_text(),
        "assets": sorted(os.listdir(out_dir / "assets")),
        "files": sorted(man["files"]),
    }


def check_output(out_dir: Path, refs: dict) -> str:
    """Assert the invariant; returns "none" or the source of the complete output found."""
    import mujoco

    names = visible(out_dir)
    if "scene.xml" not in names:
        # with --samples K the per-sample MJCFs arrive just before scene.xml, each complete
        for n in names:
            if n.endswith(".xml"):
                assert n.startswith("scene_"), names
                mujoco.MjModel.from_xml_path(str(out_dir / n))
        return "none"
    assert "scene.json" in names, names
    snap = snapshot(out_dir)
    assert snap["source"] in refs and not snap["source"].startswith("seconds_"), snap["source"]
    ref = refs[snap["source"]]
    assert snap["xml"] == ref["xml"], "scene.xml is not the XML of the output its manifest names"
    assert snap["assets"] == ref["assets"]
    assert names == snap["files"], (names, snap["files"])
    mujoco.MjModel.from_xml_path(str(out_dir / "scene.xml"))
    return snap["source"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Two captures with different scenes, and their reference outputs."""
    root = tmp_path_factory.mktemp("faults")
    a = write_capture(root / "A", boxes=DEFAULT_BOXES)
    b = write_capture(root / "B", boxes=BOXES_B)
    refs = {}
    for cap in (a, b):
        out = root / f"ref_{cap.name}"
        t0 = time.perf_counter()
        subprocess.run(
            _cli() + _scene(cap, out),
            check=True,
            capture_output=True,
        )
        refs[str(cap)] = snapshot(out)
        refs[f"seconds_{cap.name}"] = time.perf_counter() - t0
    assert refs[str(a)]["xml"] != refs[str(b)]["xml"]
    return a, b, refs, root


def _fresh_previous(root: Path, a: Path, name: str) -> Path:
    """A folder holding exactly the complete output of capture ``a`` (its reference run)."""
    out = root / name
    shutil.rmtree(out, ignore_errors=True)
    shutil.copytree(root / f"ref_{a.name}", out)
    return out


def _recover_and_check(out: Path, b: Path, refs: dict, samples: int = 1) -> None:
    """The next run (in this process, to save start-up time) succeeds and cleans up."""
    from real2sim.io import load_observation
    from real2sim.scene import make_scene

    before = (
        {e: sorted(os.listdir(out / e)) if (out / e).is_dir() else None for e in os.listdir(out)}
        if out.exists()
        else None
    )
    try:
        make_scene(load_observation(b), out / "scene.xml", backend="geometric", samples=samples)
    except Exception as e:
        raise AssertionError(f"recovery run failed: {e}\nafter the kill: {before}") from e
    assert check_output(out, refs) == str(b)
    assert hidden(out) == [], hidden(out)  # stale staging, old output and lock all cleaned


def _kill_at_each_rename(a, b, refs, root, name, previous=True, samples=1) -> list[str]:
    """Run B over A (or over nothing), SIGKILLed before its k-th rename, for k = 0, 1, ...
    until a run completes; check the invariant and recovery after each. Returns the states."""
    seen = []
    for k in range(60):
        out = _fresh_previous(root, a, name) if previous else root / f"{name}_{k}"
        p = subprocess.run(
            CHILD + ["--kill-at-rename", str(k), "--"] + _scene(b, out, "--samples", str(samples)),
            capture_output=True,
            text=True,
        )
        state = check_output(out, refs)
        if p.returncode == 0:  # k is past the last rename: the run completed
            assert state == str(b)
            return seen
        assert p.returncode == -signal.SIGKILL, (k, p.returncode, p.stderr)
        seen.append(state)
        _recover_and_check(out, b, refs, samples)
    raise AssertionError("the run never completed")


def test_kill_at_every_publishing_step(inputs):
    """SIGKILL just before each rename (os.rename / os.replace) of a run that replaces a previous
    output: before the first move the previous output is intact, then there is none, never a mix;
    the new one appears only complete."""
    a, b, refs, root = inputs
    seen = _kill_at_each_rename(a, b, refs, root, "steps")
    assert len(seen) >= 6, seen  # 3 entries leave, 3 arrive
    assert seen[0] == str(a) and "none" in seen and str(b) not in seen, seen


@pytest.mark.slow
def test_kill_at_every_publishing_step_with_samples(inputs):
    """As above for ``--samples 2`` (scene_00.xml, scene_01.xml, assets/s00, assets/s01)."""
    a, b, refs, root = inputs
    out = root / "ref_k2"
    subprocess.run(
        _cli() + _scene(b, out, "--samples", "2"),
        check=True,
        capture_output=True,
    )
    refs = {**refs, str(b): snapshot(out)}
    seen = _kill_at_each_rename(a, b, refs, root, "steps_k2", samples=2)
    assert len(seen) >= 8 and seen[0] == str(a) and set(seen[1:]) == {"none"}, seen


def test_killed_run_without_previous_output_leaves_none(inputs):
    a, b, refs, root = inputs
    seen = _kill_at_each_rename(a, b, refs, root, "first", previous=False)
    assert len(seen) >= 3 and set(seen) == {"none"}, seen


def _kill_at_random(a, b, refs, root, n_kills: int, seed: int) -> dict:
    rng = random.Random(seed)
    duration = refs[f"seconds_{b.name}"]
    states = {}
    for i in range(n_kills):
        out = _fresh_previous(root, a, "random")
        delay = rng.uniform(0.3 * duration, 1.3 * duration)  # start-up, work and publication
        proc = subprocess.Popen(
            _cli() + _scene(b, out),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        state = check_output(out, refs)
        states[state] = states.get(state, 0) + 1
        _recover_and_check(out, b, refs)
    return states


def test_kill_at_random_times(inputs):
    a, b, refs, root = inputs
    states = _kill_at_random(a, b, refs, root, n_kills=4, seed=int(time.time()))
    assert sum(states.values()) == 4


@pytest.mark.slow
def test_kill_at_random_times_many(inputs):
    a, b, refs, root = inputs
    states = _kill_at_random(a, b, refs, root, n_kills=60, seed=0)
    print("states after 60 random kills:", states)
    assert sum(states.values()) == 60


# ---- concurrent writers ----------------------------------------------------------------------


def test_two_concurrent_runs_one_wins_cleanly(inputs):
    a, b, refs, root = inputs
    for rnd in range(2):
        out = root / f"race_{rnd}"
        procs = [
            subprocess.Popen(
                _cli() + _scene(c, out),
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for c in (a, b)
        ]
        res = [(p.wait(), p.stderr.read()) for p in procs]
        for rc, err in res:
            assert rc in (0, 2), err
            if rc == 2:
                assert "Another real2sim process" in err, err
        assert any(rc == 0 for rc, _ in res)
        assert check_output(out, refs) in (str(a), str(b))
        assert hidden(out) == []


def _hold_lock(out_dir: str, hold: float, log, barrier):
    from real2sim.errors import OutputError
    from real2sim.output import output_lock

    barrier.wait()
    try:
        with output_lock(Path(out_dir), "scene"):
            t0 = time.monotonic()
            time.sleep(hold)
            log.put((os.getpid(), t0, time.monotonic()))
    except OutputError:
        log.put((os.getpid(), None, None))


def test_lock_is_mutually_exclusive(tmp_path):
    """Eight processes race for the lock at once: at most one holds it at any time."""
    ctx = mp.get_context("fork")
    log, barrier = ctx.Queue(), ctx.Barrier(8)
    ps = [ctx.Process(target=_hold_lock, args=(str(tmp_path), 0.2, log, barrier)) for _ in range(8)]
    for p in ps:
        p.start()
    for p in ps:
        p.join(30)
    got = [log.get(timeout=5) for _ in ps]
    held = sorted((t0, t1) for _, t0, t1 in got if t0 is not None)
    assert len(held) >= 1
    for (s0, e0), (s1, e1) in itertools.pairwise(held):
        assert s1 >= e0, f"two holders at once: {held}"
    assert not (tmp_path / ".scene.lock").exists()


def test_lock_of_killed_holder_is_taken_over(tmp_path):
    """A holder killed with SIGKILL leaves its lock file; the next run takes it over."""
    code = (
        "import os,sys,signal; from pathlib import Path; from real2sim.output import "
        "output_lock\nwith output_lock(Path(sys.argv[1]), 'scene'):\n"
        "    os.kill(os.getpid(), signal.SIGKILL)"
    )
    p = subprocess.run([sys.executable, "-c", code, str(tmp_path)])
    assert p.returncode == -signal.SIGKILL
    assert (tmp_path / ".scene.lock").exists()
    from real2sim.output import output_lock

    with output_lock(tmp_path, "scene"):
        assert (tmp_path / ".scene.lock").read_text() == str(os.getpid())
    assert not (tmp_path / ".scene.lock").exists()


def test_flock_holder_is_refused(inputs, tmp_path):
    """While another process holds the lock, ``real2sim scene`` refuses and writes nothing."""
    a, _b, refs, _root = inputs
    out = tmp_path / "held"
    code = (
        "import sys,time; from pathlib import Path; from real2sim.output import output_lock\n"
        "with output_lock(Path(sys.argv[1]), 'scene'):\n"
        "    print('locked', flush=True); time.sleep(30)"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        p = subprocess.run(
            _cli() + _scene(a, out),
            capture_output=True,
            text=True,
        )
        assert p.returncode == 2 and "Another real2sim process" in p.stderr, p.stderr
        assert f"pid {holder.pid}" in p.stderr
        assert visible(out) == []
    finally:
        holder.kill()
        holder.wait()
    p = subprocess.run(
        _cli() + _scene(a, out),
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stderr
    assert check_output(out, refs) == str(a)


# ---- long runs resume after a kill -------------------------------------------------------------


def _tree_digest(root: Path, skip=("synth_shard_",)) -> dict:
    out = {}
    for f in sorted(root.rglob("*")):
        rel = f.relative_to(root).as_posix()
        if f.is_file() and not any(rel.startswith(s) for s in skip):
            out[rel] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def _synth_cmd(out: Path, n: int) -> list[str]:
    return _cli() + [
        "synth",
        "--layout",
        "table",
        "--n",
        str(n),
        "--seed",
        "3",
        "--views",
        "1",
        "--resolution",
        "64x48",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(out),
    ]


def _kill_when(proc, cond, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        if cond():
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.02)
    proc.wait()


def test_synth_resumes_after_kill(tmp_path):
    """Kill ``real2sim synth`` after some scenes, rerun: finished scenes are not redone and the
    result equals an uninterrupted run, byte for byte."""
    n = 3
    ref = tmp_path / "ref"
    p = subprocess.run(_synth_cmd(ref, n), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        _synth_cmd(out, n), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    _kill_when(
        proc, lambda: len([d for d in out.glob("scene_*") if not d.name.startswith(".")]) >= 1
    )
    done = {d.name: d.stat().st_mtime_ns for d in out.glob("scene_*")}
    assert 1 <= len(done) < n, done
    p = subprocess.run(_synth_cmd(out, n), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    for name, mtime in done.items():  # not rewritten
        assert (out / name).stat().st_mtime_ns == mtime, name
    assert _tree_digest(out) == _tree_digest(ref)
    assert not [e for e in os.listdir(out) if e.startswith(".")]


@pytest.mark.slow
def test_two_concurrent_synth_runs_do_not_mix(tmp_path):
    """Two ``real2sim synth`` on one --out at once: each exits 0 or refuses (2); the folder ends
    up exactly as one uninterrupted run leaves it."""
    ref = tmp_path / "ref"
    assert subprocess.run(_synth_cmd(ref, 3), capture_output=True).returncode == 0
    out = tmp_path / "both"
    procs = [
        subprocess.Popen(
            _synth_cmd(out, 3), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
        )
        for _ in range(2)
    ]
    res = [(p.wait(), p.stderr.read()) for p in procs]
    assert all(rc in (0, 2) for rc, _ in res) and any(rc == 0 for rc, _ in res), res
    assert "Traceback" not in "".join(err for _, err in res)
    assert _tree_digest(out) == _tree_digest(ref)
    assert not [e for e in os.listdir(out) if e.startswith(".")]


@pytest.mark.slow
def test_eval_resumes_after_kill(tmp_path):
    """Kill ``real2sim eval`` after some views, rerun: per-view results equal an uninterrupted
    run's and views already done are not recomputed."""
    data = tmp_path / "data"
    subprocess.run(_synth_cmd(data, 4), check=True, capture_output=True)

    def cmd(out):
        return _cli() + [
            "eval",
            "--data",
            str(data),
            "--backend",
            "geometric",
            "--out",
            str(out),
            "--no-retention",
        ]

    ref = tmp_path / "ref"
    p = subprocess.run(cmd(ref), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    ref_views = sorted((ref / "geometric" / "views").glob("*.json"))
    assert len(ref_views) >= 2
    out = tmp_path / "killed"
    proc = subprocess.Popen(cmd(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _kill_when(proc, lambda: len(list((out / "geometric" / "views").glob("*.json"))) >= 1)
    done = {f.name: f.stat().st_mtime_ns for f in (out / "geometric" / "views").glob("*.json")}
    assert done
    p = subprocess.run(cmd(out), capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    for name, mtime in done.items():
        assert (out / "geometric" / "views" / name).stat().st_mtime_ns == mtime, name

    def strip(f):  # timings differ between runs
        return _drop_timings(json.loads(f.read_text()))

    for f in ref_views:
        assert strip(out / "geometric" / "views" / f.name) == strip(f), f.name


def _drop_timings(d):
    if isinstance(d, dict):
        return {
            k: _drop_timings(v)
            for k, v in d.items()
            if not any(w in k for w in ("time", "timing", "second", "warmup"))
        }
    if isinstance(d, list):
        return [_drop_timings(v) for v in d]
    return d


def _train(data: Path, run: Path, steps: int, kill_at_rename: int | None = None):
    argv = [
        "-v",
        "train",
        "--stage",
        "vae-occ",
        "--config",
        "cpu",
        "--data",
        str(data),
        "--out",
        str(run),
        "--steps",
        str(steps),
        "--threads",
        "1",
    ]
    cmd = (
        CHILD + ["--kill-at-rename", str(kill_at_rename), "--", *argv]
        if kill_at_rename is not None
        else _cli() + argv
    )
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def train_data(tmp_path_factory):
    pytest.importorskip("coda_model.train")
    data = tmp_path_factory.mktemp("train") / "data"
    subprocess.run(_synth_cmd(data, 3), check=True, capture_output=True)
    return data


@pytest.mark.slow
def test_train_resumes_after_kill(train_data, tmp_path):
    """A run with a checkpoint at step 2 is continued to 6 and SIGKILLed before it saves; the
    rerun resumes at step 2 (finished work kept, not redone) and ends at 6 with a loadable
    checkpoint."""
    run = tmp_path / "run"
    assert _train(train_data, run, 2).returncode == 0
    p = _train(train_data, run, 6, kill_at_rename=0)
    assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
    p = _train(train_data, run, 6)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "resumed" in p.stderr and "at step 2" in p.stderr, p.stderr[-2000:]
    assert json.loads(p.stdout.strip().splitlines()[-1])["step"] == 6
    from coda_model.checkpoint import load_checkpoint

    load_checkpoint(run / "vae-occ", "vae-occ")


@pytest.mark.slow
@pytest.mark.parametrize("k", [1, 3, 4])  # inside the new folder; OUT moved aside; new moved in
def test_train_kill_during_checkpoint_save_keeps_a_checkpoint(train_data, tmp_path, k):
    run = tmp_path / "run"
    assert _train(train_data, run, 2).returncode == 0
    p = _train(train_data, run, 4, kill_at_rename=k)
    assert p.returncode == -signal.SIGKILL
    p = _train(train_data, run, 4)
    assert p.returncode == 0, p.stderr[-1500:]
    assert json.loads(p.stdout.strip().splitlines()[-1])["step"] == 4
    assert sorted(q.name for q in run.iterdir()) == ["vae-occ"]  # no leftovers beside it
