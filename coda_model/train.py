"""Trainer of every stage: AdamW (0.9, 0.95), warm-up then cosine or constant learning rate,
gradient clipping, EMA weights for evaluation, bf16 autocast on CUDA, optional LoRA, resumable
checkpoints, periodic validation, and data parallelism over ``torchrun`` processes (DDP; gloo on
CPU, NCCL on GPU).

Run folder layout: ``RUN/<stage>/`` with config.json, model.safetensors, ema.safetensors,
optimizer.pt, state.json, metrics.jsonl; each save replaces the folder whole. Flow stages read the frozen autoencoders from ``RUN/vae-*``.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.distributed as dist
from torch import nn

from coda_model.checkpoint import load_checkpoint, read_meta, save_checkpoint
from coda_model.configs import CodaConfig, TrainConfig
from coda_model.data import SceneExample
from coda_model.errors import CheckpointError, ConfigError
from coda_model.lora import apply_lora, trainable_parameters
from coda_model.models import build_model, load_frozen_vaes
from coda_model.tasks import TASKS, fit_latent_stats

log = logging.getLogger(__name__)


def lr_factor(step: int, tc: TrainConfig) -> float:
    """Learning-rate multiplier at ``step``: linear warm-up, then cosine to lr_min or constant."""
    if step < tc.warmup:
        return (step + 1) / tc.warmup
    if tc.schedule == "constant":
        return 1.0
    p = min(1.0, (step - tc.warmup) / max(1, tc.steps - tc.warmup))
    floor = tc.lr_min / tc.lr
    return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * p))


def recover_checkpoint(out: Path) -> None:
    """Undo what a kill during :meth:`Trainer.save` left beside ``out``.

    ``save`` writes ``.<name>.tmp-PID`` completely, renames ``out`` to ``.<name>.old-PID`` and
    the temporary folder to ``out``. Killed before the second rename, ``out`` is missing: the
    old folder is put back. Leftover temporary and old folders are removed.
    """
    out = Path(out)
    olds = sorted(out.parent.glob(f".{out.name}.old-*"), key=lambda q: q.stat().st_mtime)
    if olds and not out.exists():
        os.replace(olds.pop(), out)
    for q in [*olds, *out.parent.glob(f".{out.name}.tmp-*")]:
        shutil.rmtree(q, ignore_errors=True)


class EMA:
    """Exponential moving average of a model's parameters and buffers (a frozen copy).

    The decay warms up as ``min(decay, (1 + t) / (10 + t))`` at update ``t`` (0-based), so a
    short run's EMA follows the trained weights instead of staying near the initialisation:
    with a constant 0.999, 400 steps would leave 67% of the random initial weights in the EMA.
    """

    def __init__(self, model: nn.Module, decay: float):
        self.decay = decay
        self.model = copy.deepcopy(model).eval().requires_grad_(False)

    def decay_at(self, step: int) -> float:
        """Decay used by the update after ``step`` finished optimiser steps."""
        return min(self.decay, (1.0 + step) / (10.0 + step))

    @torch.no_grad()
    def update(self, model: nn.Module, step: int) -> None:
        d = self.decay_at(step)
        src = dict(model.named_parameters())
        for name, p in self.model.named_parameters():
            p.lerp_(src[name].detach(), 1 - d)
        for (name, b), (_, bs) in zip(self.model.named_buffers(), model.named_buffers()):
            b.copy_(bs)


@dataclass
class DistInfo:
    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0


def setup_distributed(device: str) -> DistInfo:
    """Initialise torch.distributed when launched by torchrun (WORLD_SIZE > 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo")
    info = DistInfo(dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")))
    return info


@dataclass
class TrainResult:
    """Summary of a run: final step, last training loss, validation loss, throughput."""

    step: int
    loss: float
    val_loss: float | None
    samples_per_s: float
    history: list[float] = field(default_factory=list)


class Trainer:
    """Train one stage.

    Args:
        stage: vae-occ | vae-shape | vae-id | occ | shape | id.
        cfg: the model config.
        examples: cached training examples (:class:`~coda_model.data.SceneExample`).
        run_dir: run folder; the stage writes ``run_dir/stage``; flow stages read the VAEs there.
        steps, batch_size: override the config's TrainConfig.
        lora: train LoRA adapters on the transformer (rank/alpha from the flow config) on top of
            ``base`` (a checkpoint folder of the same stage), base weights frozen.
        vaes: frozen autoencoders (default: loaded from ``vae_dir``, default run_dir).
        init: a checkpoint folder of the same stage and representation (a run's stage or shipped
            weights) whose weights (EMA where stored) start a new run: fine-tuning, step 0,
            fresh optimiser. Ignored when ``run_dir/stage`` already holds a run to resume.
        sample_every: override of the config's ``sample_every`` (0 = no sampled figures).
        progress: optional callable(step, total, metrics) for the CLI's progress bar.
    """

    def __init__(
        self,
        stage: str,
        cfg: CodaConfig,
        examples: list[SceneExample],
        run_dir: Path,
        steps: int | None = None,
        batch_size: int | None = None,
        device: str = "cpu",
        seed: int = 0,
        resume: bool = True,
        lora: bool = False,
        base: Path | None = None,
        vaes: dict | None = None,
        vae_dir: Path | None = None,
        init: Path | None = None,
        sample_every: int | None = None,
        val_fraction: float = 0.1,
        progress=None,
    ):
        self.stage, self.cfg, self.device, self.seed = stage, cfg, device, seed
        tc = cfg.train_for(stage)
        overrides = {
            k: v
            for k, v in (
                ("steps", steps),
                ("batch_size", batch_size),
                ("sample_every", sample_every),
            )
            if v is not None and (v or k == "sample_every")
        }
        self.tc = TrainConfig(**{**tc.__dict__, **overrides})
        self.dist = setup_distributed(device)
        self.out = Path(run_dir) / stage
        self.progress = progress
        n_val = int(len(examples) * val_fraction) if len(examples) >= 10 else 0
        self.val_idx = (
            list(range(len(examples)))[:: max(1, len(examples) // n_val)][:n_val] if n_val else []
        )
        self.train_idx = [i for i in range(len(examples)) if i not in set(self.val_idx)]
        if stage in ("occ", "shape", "id") and vaes is None:
            vaes = load_frozen_vaes(vae_dir or run_dir, cfg, stage, device)
        self.task = TASKS[stage](cfg, examples, vaes)
        torch.manual_seed(seed)
        self.model = build_model(stage, cfg).to(device)
        self.lora = None
        if lora:
            if stage.startswith("vae"):
                raise ConfigError(
                    "LoRA applies to the flows (occ, shape, id), not to "
                    f"{stage!r}; the autoencoders train fully and then freeze."
                )
            fc = cfg.flow(stage)
            if fc.lora_rank <= 0:
                raise ConfigError(
                    f"--lora needs {stage}_flow.lora_rank > 0 in config "
                    f"{cfg.name!r} (the 'paper' config uses r=64, alpha=128)."
                )
            if base is not None:
                _, state, _ = load_checkpoint(base, stage)
                self.model.load_state_dict(state)
            apply_lora(self.model, fc.lora_rank, fc.lora_alpha)
            self.lora = {"rank": fc.lora_rank, "alpha": fc.lora_alpha}
            self.model.to(device)
        self.ema = EMA(self.model, self.tc.ema_decay)
        self.opt = torch.optim.AdamW(
            trainable_parameters(self.model),
            lr=self.tc.lr,
            betas=self.tc.betas,
            weight_decay=self.tc.weight_decay,
        )
        self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, lambda s: lr_factor(s, self.tc))
        self.step = 0
        recover_checkpoint(self.out)
        if resume and (self.out / "state.json").exists():
            self._resume()
        elif init is not None:
            self._init_from(Path(init))
        self.ddp = self.model
        if self.dist.world > 1:
            ids = [self.dist.local_rank] if device.startswith("cuda") else None
            self.ddp = nn.parallel.DistributedDataParallel(
                self.model, device_ids=ids, find_unused_parameters=True
            )
        self.amp = (
            self.tc.amp in ("auto", "bf16") and device.startswith("cuda")
        ) or self.tc.amp == "bf16"

    # -- checkpoints --------------------------------------------------------------------------
    def save(self) -> None:
        if not self.dist.main:
            return
        if self.stage.startswith("vae"):
            for m in (self.model, self.ema.model):
                fit_latent_stats(self.stage, m, self.task)
        extra = {"step": self.step, "stage": self.stage}
        if self.lora:
            extra["lora"] = self.lora
        # the whole checkpoint goes into a sibling folder that then replaces OUT (two renames;
        # a kill between them is rolled back by recover_checkpoint), so weights, config.json,
        # optimizer state and step always belong together
        tmp = self.out.with_name(f".{self.out.name}.tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        save_checkpoint(
            tmp, self.stage, self.cfg, self.model.state_dict(), self.ema.model.state_dict(), extra
        )
        torch.save(
            {"opt": self.opt.state_dict(), "sched": self.sched.state_dict()}, tmp / "optimizer.pt"
        )
        (tmp / "state.json").write_text(json.dumps({"step": self.step}))
        if (self.out / "metrics.jsonl").exists():
            shutil.copy2(self.out / "metrics.jsonl", tmp / "metrics.jsonl")
        old = self.out.with_name(f".{self.out.name}.old-{os.getpid()}")
        shutil.rmtree(old, ignore_errors=True)
        if self.out.exists():
            os.replace(self.out, old)
        os.replace(tmp, self.out)
        shutil.rmtree(old, ignore_errors=True)

    def _init_from(self, folder: Path) -> None:
        """Weights of ``folder`` (same stage, same representation) into model and EMA."""
        ck_cfg, state, _ = load_checkpoint(folder, self.stage, "ema")
        net = {"vae-occ": "occ_vae", "vae-shape": "shape_vae", "vae-id": "id_vae"}
        attr = net.get(self.stage, f"{self.stage}_flow")
        if ck_cfg.grid != self.cfg.grid or getattr(ck_cfg, attr) != getattr(self.cfg, attr):
            raise CheckpointError(
                f"--init {folder} holds a {self.stage!r} model of config {ck_cfg.name!r}, "
                f"whose grids or network differ from config {self.cfg.name!r}; start from "
                f"scratch or pick a checkpoint of the same config."
            )
        state = {k: v.float() if v.is_floating_point() else v for k, v in state.items()}
        self.model.load_state_dict(state)
        self.ema.model.load_state_dict(state)
        log.info("initialised %s from %s", self.stage, folder)

    def _resume(self) -> None:
        meta = read_meta(self.out, self.stage)
        if meta["config"]["name"] != self.cfg.name:
            raise CheckpointError(
                f"{self.out} holds a run of config {meta['config']['name']!r}; "
                f"use another --out or --config {meta['config']['name']}."
            )
        _, state, _ = load_checkpoint(self.out, self.stage, "model")
        _, ema_state, _ = load_checkpoint(self.out, self.stage, "ema")
        self.model.load_state_dict(state)
        self.ema.model.load_state_dict(ema_state)
        opt = torch.load(self.out / "optimizer.pt", map_location=self.device)
        self.opt.load_state_dict(opt["opt"])
        self.sched.load_state_dict(opt["sched"])
        self.step = int(json.loads((self.out / "state.json").read_text())["step"])
        log.info("resumed %s at step %d", self.out, self.step)

    # -- loop ---------------------------------------------------------------------------------
    def _indices(self, gen: torch.Generator, pool: list[int]) -> list[int]:
        sel = torch.randint(len(pool), (self.tc.batch_size,), generator=gen)
        return [pool[int(i)] for i in sel]

    def train_step(self) -> float:
        gen = torch.Generator().manual_seed(
            self.seed * 1_000_003 + self.step * 7919 + self.dist.rank * 104_729
        )
        self.model.train()
        idx = self._indices(gen, self.train_idx)
        with torch.autocast(
            device_type="cuda" if self.device.startswith("cuda") else "cpu",
            dtype=torch.bfloat16,
            enabled=self.amp,
        ):
            out = self.task.loss(self.ddp, idx, gen, self.device)
        self.opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        if self.tc.grad_clip > 0:
            nn.utils.clip_grad_norm_(trainable_parameters(self.model), self.tc.grad_clip)
        self.opt.step()
        self.sched.step()
        self.ema.update(self.model, self.step)
        self.step += 1
        return float(out["loss"].detach())

    @torch.no_grad()
    def validate(self, batches: int = 4) -> float | None:
        """Mean loss of the EMA weights on held-out views (fixed seeds: comparable over time)."""
        if not self.val_idx:
            return None
        losses = []
        for b in range(batches):
            gen = torch.Generator().manual_seed(10_000 + b)
            idx = self._indices(gen, self.val_idx)
            losses.append(float(self.task.loss(self.ema.model, idx, gen, self.device)["loss"]))
        return sum(losses) / len(losses)

    def fit(self) -> TrainResult:
        # Denormal Adam moments are ~100x slower on CPUs, so flush them while training. The
        # flag is process-wide (the CPU's FTZ/DAZ bits): restore it after, because scipy's
        # KD-tree build recurses without end on denormal coordinate gaps (seen as a segfault
        # in the evaluation harness run in the same process).
        torch.set_flush_denormal(True)
        try:
            return self._fit()
        finally:
            torch.set_flush_denormal(False)

    @torch.no_grad()
    def sampled(self) -> dict[str, float]:
        """Sampled held-out figures of the EMA weights (:mod:`coda_model.validation`) on the
        first ``sample_views`` held-out views; empty for stages without them."""
        from coda_model.validation import sampled_metrics

        if not self.val_idx:
            return {}
        return sampled_metrics(
            self.task, self.ema.model, self.val_idx[: self.tc.sample_views], self.device
        )

    def _log_metrics(
        self, losses: list[float], val: float | None, seconds: float, sampled: dict | None = None
    ) -> None:
        """Append one line to ``OUT/metrics.jsonl``: step, mean loss of the last steps, the
        latest validation loss, learning rate, seconds since this process started and, on
        the steps that compute them, the sampled held-out figures."""
        rec = {
            "step": self.step,
            "loss": sum(losses) / max(len(losses), 1),
            "val": val,
            "lr": self.sched.get_last_lr()[0],
            "seconds": round(seconds, 2),
        }
        if sampled:
            rec["sampled"] = sampled
        self.out.mkdir(parents=True, exist_ok=True)
        with open(self.out / "metrics.jsonl", "a") as f:
            f.write(json.dumps(rec) + "\n")

    def _fit(self) -> TrainResult:
        tc = self.tc
        history, val = [], None
        t0, s0 = time.perf_counter(), self.step
        while self.step < tc.steps:
            loss = self.train_step()
            history.append(loss)
            if tc.val_every and self.step % tc.val_every == 0:
                val = self.validate()
            sampled = None
            if tc.sample_every and self.step % tc.sample_every == 0 and self.dist.main:
                sampled = self.sampled()
                if sampled:
                    log.info("step %d sampled held-out: %s", self.step, sampled)
            if self.progress and self.dist.main:
                self.progress(self.step, tc.steps, {"loss": loss, "val": val})
            if (tc.log_every and self.step % tc.log_every == 0 or sampled) and self.dist.main:
                self._log_metrics(history[-tc.log_every :], val, time.perf_counter() - t0, sampled)
            if tc.ckpt_every and self.step % tc.ckpt_every == 0:
                self.save()
        dt = time.perf_counter() - t0
        self.save()
        rate = (self.step - s0) * tc.batch_size * self.dist.world / dt if dt > 0 else 0.0
        return TrainResult(self.step, history[-1] if history else float("nan"), val, rate, history)
