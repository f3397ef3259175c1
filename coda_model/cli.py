"""Subcommands of coda_model in the one ``real2sim`` CLI: ``train``, ``sample`` and ``export``.

    real2sim train --stage vae-occ --config cpu --data data/synth --out runs/cpu
    real2sim sample --run runs/cpu --input data/synth/scene_0000/view_00 --samples 8
    real2sim export --run runs/cpu --out coda_model/weights/cpu

``add_arguments(parser)`` / ``run(args) -> int`` are ``real2sim train``; ``add_sample_arguments``
/ ``run_sample`` and ``add_export_arguments`` / ``run_export`` are ``real2sim sample`` and
``real2sim export`` (wired in ``real2sim/cli.py``).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

from coda_model.configs import STAGES, available_configs
from coda_model.errors import DataError
from real2sim.reconstruction import object_name

log = logging.getLogger(__name__)


def _device(name: str) -> str:
    import torch

    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return name


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``train``."""
    parser.add_argument(
        "--stage",
        required=True,
        choices=STAGES,
        help="what to train: the three autoencoders first, then the flows",
    )
    parser.add_argument("--config", default="cpu", choices=available_configs())
    parser.add_argument(
        "--data",
        required=True,
        type=Path,
        help="dataset directory (view folders written by `real2sim synth`)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="run folder (default runs/coda-CONFIG); the stage goes to OUT/STAGE",
    )
    parser.add_argument("--steps", type=int, default=None, help="total steps (default: config)")
    parser.add_argument("--batch-size", type=int, default=None)
    parser.add_argument("--device", default="auto", help="auto | cpu | cuda | cuda:N")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--no-resume",
        action="store_true",
        help="start from scratch even if OUT/STAGE holds a checkpoint",
    )
    parser.add_argument(
        "--lora",
        action="store_true",
        help="train LoRA adapters (rank/alpha of the config) on a frozen base",
    )
    parser.add_argument(
        "--base", type=Path, default=None, help="checkpoint folder of the same stage to put LoRA on"
    )
    parser.add_argument(
        "--vae-run",
        type=Path,
        default=None,
        help="run folder holding the trained autoencoders (default: --out), "
        "e.g. to train an ablation's flows on the full model's VAEs",
    )
    parser.add_argument(
        "--init",
        type=Path,
        default=None,
        help="checkpoint folder of the same stage to start from (fine-tuning, e.g. "
        "coda_model/weights/cpu/shape); ignored when OUT/STAGE holds a run to resume",
    )
    parser.add_argument(
        "--sample-every",
        type=int,
        default=None,
        help="steps between sampled held-out figures (stages 2, 3; default: config, 0 = off)",
    )
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument(
        "--cache-workers",
        type=int,
        default=1,
        help="processes that build the target cache (first run on a dataset)",
    )


def run(args: argparse.Namespace) -> int:
    """``train``: cache targets once, train one stage, write OUT/STAGE. Returns 0."""
    import os

    import torch
    from tqdm import tqdm

    from coda_model.configs import get_config
    from coda_model.data import SceneCache
    from coda_model.train import Trainer

    if args.threads:
        torch.set_num_threads(args.threads)
    cfg = get_config(args.config)
    out = args.out or Path("runs") / f"coda-{cfg.name}"
    device = _device(args.device)
    if device.startswith("cuda") and "LOCAL_RANK" in os.environ:
        device = f"cuda:{int(os.environ['LOCAL_RANK'])}"
    rank0 = int(os.environ.get("RANK", "0")) == 0
    cache = SceneCache(args.data, cfg, progress=tqdm if rank0 else None)
    if rank0:
        cache.build(args.cache_workers)
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        import torch.distributed as dist

        from coda_model.train import setup_distributed

        setup_distributed(device)
        dist.barrier()  # others wait for rank 0's cache
    examples = cache.load_all()
    bar = tqdm(total=None, disable=not rank0, desc=f"train {args.stage}", unit="step")
    t0: list = []

    def progress(step, total, metrics):
        now = time.perf_counter()
        if bar.total is None:
            bar.reset(total=total)
            bar.update(step - 1)
            t0[:] = [now, step]
        bar.update(1)
        done, dt = step - t0[1], now - t0[0]
        rate = done * trainer.tc.batch_size * trainer.dist.world / dt if dt > 0 else 0.0
        post = {"loss": f"{metrics['loss']:.4f}", "samples/s": f"{rate:.1f}"}
        if metrics.get("val") is not None:
            post["val"] = f"{metrics['val']:.4f}"
        bar.set_postfix(post)

    trainer = Trainer(
        args.stage,
        cfg,
        examples,
        out,
        steps=args.steps,
        batch_size=args.batch_size,
        device=device,
        seed=args.seed,
        resume=not args.no_resume,
        lora=args.lora,
        base=args.base,
        vae_dir=args.vae_run,
        init=args.init,
        sample_every=args.sample_every,
        progress=progress,
    )
    result = trainer.fit()
    bar.close()
    if rank0:
        log.info(
            "trained %s to step %d: loss %.4f, %.1f samples/s, checkpoint %s",
            args.stage,
            result.step,
            result.loss,
            result.samples_per_s,
            out / args.stage,
        )
        print(
            json.dumps(
                {
                    "stage": args.stage,
                    "step": result.step,
                    "loss": result.loss,
                    "val_loss": result.val_loss,
                    "samples_per_s": result.samples_per_s,
                    "checkpoint": str(out / args.stage),
                }
            )
        )
    return 0


def add_sample_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``sample``."""
    parser.add_argument("--run", required=True, type=Path, help="run folder with the flows")
    parser.add_argument(
        "--vae-run", type=Path, default=None, help="run folder of the autoencoders (default: --run)"
    )
    parser.add_argument("--input", required=True, type=Path, help="RGB-D view folder")
    parser.add_argument("--out", type=Path, default=Path("out/coda"))
    parser.add_argument("--samples", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--solver", choices=("euler", "heun"), default=None)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")


def _load_observation(path: Path):
    try:
        from real2sim.io import load_observation
    except ImportError:
        load_observation = None
    if load_observation is not None:
        return load_observation(path)
    try:
        from real2sim.synth.ground_truth import load_ground_truth
    except ImportError as e:
        raise DataError(
            f"Cannot read {path}: neither real2sim.io nor real2sim.synth is "
            f"available in this installation."
        ) from e
    return load_ground_truth(path).observation


def run_sample(args: argparse.Namespace) -> int:
    """``sample``: K completions of one view, written as OBJ files per sample."""
    import torch

    from coda_model.pipeline import CodaPipeline

    if args.threads:
        torch.set_num_threads(args.threads)
    pipe = CodaPipeline.from_run(
        args.run,
        device=_device(args.device),
        steps=args.steps,
        solver=args.solver,
        vae_dir=args.vae_run,
    )
    obs = _load_observation(args.input)
    t = time.perf_counter()
    samples = pipe.run(obs, samples=args.samples, seed=args.seed)
    dt = time.perf_counter() - t
    for s in samples:
        d = args.out / f"sample_{s.seed:03d}"
        d.mkdir(parents=True, exist_ok=True)
        s.mesh.export(d / "scene.obj")
        for i, m in enumerate(s.environment):
            m.export(d / f"env_{i:02d}.obj")
        for i, m in enumerate(s.objects):
            m.export(d / f"{object_name(i)}.obj")
    print(
        json.dumps(
            {
                "samples": len(samples),
                "seconds": dt,
                "timings": samples[0].timings,
                "objects": [len(s.objects) for s in samples],
                "out": str(args.out),
            }
        )
    )
    return 0


def add_export_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``export``."""
    parser.add_argument("--run", required=True, type=Path, help="training run with the stages")
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        help="folder to write (e.g. coda_model/weights/cpu); replaced atomically",
    )
    parser.add_argument("--stages", nargs="+", default=list(STAGES), choices=STAGES)
    parser.add_argument(
        "--dtype",
        default="float16",
        choices=("float16", "bfloat16", "float32"),
        help="storage type of the floating-point weights (default float16: half "
        "the size; loading casts them back to float32)",
    )


def run_export(args: argparse.Namespace) -> int:
    """``export``: the EMA weights of every stage, without optimiser state, for shipping.

    Each ``OUT/<stage>/`` holds ``config.json`` (config, sha256, training step, storage dtype)
    and ``model.safetensors`` (the EMA weights, float16 by default). The folder is built next to OUT and renamed into
    place, so a failed export leaves the previous one intact.
    """
    import shutil
    import tempfile

    import torch

    from coda_model.checkpoint import load_checkpoint, save_checkpoint

    out = args.out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        sizes = {}
        for stage in args.stages:
            cfg, state, meta = load_checkpoint(args.run / stage, stage, "ema")
            dtype = getattr(torch, args.dtype)
            state = {k: v.to(dtype) if v.is_floating_point() else v for k, v in state.items()}
            extra = {
                "weights": "ema",
                "stored_dtype": args.dtype,
                **{
                    k: v
                    for k, v in meta.items()
                    if k not in ("format_version", "kind", "config", "sha256", "stored_dtype")
                },
            }
            save_checkpoint(tmp / stage, stage, cfg, state, None, extra)
            sizes[stage] = (tmp / stage / "model.safetensors").stat().st_size
        for f in tmp.rglob("*"):  # mkdtemp makes 0700: shipped weights are for every user
            f.chmod(0o755 if f.is_dir() else 0o644)
        tmp.chmod(0o755)
        old = out.with_name(f".{out.name}.old")
        if out.exists():
            shutil.rmtree(old, ignore_errors=True)
            out.replace(old)
        tmp.replace(out)
        shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    print(json.dumps({"out": str(out), "bytes": sizes, "total_mb": sum(sizes.values()) / 2**20}))
    return 0
