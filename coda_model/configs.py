"""Named model configurations: a registry of frozen dataclasses (DiT-style size variants).

``tiny`` is for tests (seconds on a CPU), ``cpu`` trains on a 2-core CPU in hours and samples a
scene in a few seconds, ``paper`` reaches the sizes of the paper (64^3 coarse occupancy, 512^3
fine geometry, 32-channel structured latents, LoRA r=64 / alpha=128) on a GPU cluster.

Use :func:`get_config` to look one up by name, :func:`config_to_dict` / :func:`config_from_dict`
to write it into and read it back from a checkpoint.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field

from coda_model.errors import ConfigError


@dataclass(frozen=True)
class GridConfig:
    """Voxel grids over the workspace B, normalised to [-0.5, 0.5]^3.

    Attributes:
        coarse: R_c, coarse occupancy resolution (Omega is (R_c, R_c, R_c) bool).
        fine: R_f, fine geometry resolution; each active coarse cell owns a block of
            (R_f / R_c)^3 fine cells.
        truncation: TSDF truncation [fine voxels]; stored TSDF = clip(sdf / truncation, -1, 1),
            positive outside, negative inside.
    """

    coarse: int = 32
    fine: int = 128
    truncation: float = 3.0

    def __post_init__(self):
        if self.fine % self.coarse != 0:
            raise ConfigError(
                f"grid.fine ({self.fine}) must be a multiple of grid.coarse ({self.coarse})."
            )

    @property
    def block(self) -> int:
        """Fine cells per coarse cell along one axis."""
        return self.fine // self.coarse


@dataclass(frozen=True)
class CodebookConfig:
    """Identity codebook C = {c_0 .. c_(Q-1)}, c_j in [0, 1]^dim, c_0 the environment.

    Attributes:
        size: Q, a capacity (one environment code plus Q - 1 object codes), not a count.
        dim: code channels (6: base colour RGB, metallic, roughness, opacity in the paper).
    """

    size: int = 16
    dim: int = 6


@dataclass(frozen=True)
class OccupancyVAEConfig:
    """Patch VAE: Omega (R_c^3) <-> latent grid (R_c / patch)^3 x latent_channels.

    Each latent cell encodes a patch^3 block of coarse cells by an MLP, mixed with its
    neighbours by 3^3 convolutions on the latent grid (fast on CPUs, unlike full-resolution 3D
    convolutions).

    Attributes:
        patch: coarse cells per latent cell along one axis (TRELLIS: 64^3 -> 16^3, patch 4).
        hidden: width of the MLPs and latent-grid convolutions.
        mixing: 3^3 convolution layers on the latent grid in encoder and decoder each.
        latent_channels: channels of the latent grid (TRELLIS: 8).
        kl_weight: weight of the KL term.
        pos_weight: BCE weight of occupied cells (occupancy is sparse).
    """

    patch: int = 4
    hidden: int = 128
    mixing: int = 2
    latent_channels: int = 8
    kl_weight: float = 1e-4
    pos_weight: float = 4.0


@dataclass(frozen=True)
class CellVAEConfig:
    """Per-cell MLP VAE for one coarse cell's fine block (shape: TSDF; identity: 6 codes).

    Attributes:
        hidden: MLP width.
        layers: hidden layers of encoder and decoder each.
        latent_channels: latent size per cell (32 in the paper, for Z and A).
        kl_weight: weight of the KL term.
    """

    hidden: int = 256
    layers: int = 2
    latent_channels: int = 32
    kl_weight: float = 1e-5


@dataclass(frozen=True)
class ConditionConfig:
    """Image, point-map and mask conditioning.

    Attributes:
        image_size: RGB and point map are resized to (image_size, image_size).
        patch: token stride of image and point-map tokens (tokens = (image_size / patch)^2 each).
        width: token width of the context for cross-attention.
        pixel_channels: channels of the dense per-pixel features used by feature matching.
        pixel_stride: stride of the dense feature map (1 = every resized pixel).
        image_encoder: "cnn" (trained here) or "dinov2" (frozen, local weights; see
            :mod:`coda_model.encoders.dino`).
        dino_repo: local torch.hub repo directory of DINOv2/DINOv3 (for image_encoder="dinov2").
        dino_model: hub entry point name, e.g. "dinov2_vits14".
        dino_weights: optional local weights file for that entry point.
        mask_encoder: build the 2D instance-mask encoder (object-first variant).
        mask_probability: fraction of training samples that are masked single objects.
    """

    image_size: int = 128
    patch: int = 8
    width: int = 128
    pixel_channels: int = 32
    pixel_stride: int = 2
    image_encoder: str = "cnn"
    dino_repo: str = ""
    dino_model: str = "dinov2_vits14"
    dino_weights: str = ""
    mask_encoder: bool = False
    mask_probability: float = 0.0

    def __post_init__(self):
        if self.image_encoder not in ("cnn", "dinov2"):
            raise ConfigError(
                f"condition.image_encoder must be 'cnn' or 'dinov2', got {self.image_encoder!r}."
            )
        if self.image_size % self.patch or self.image_size % self.pixel_stride:
            raise ConfigError("condition.image_size must be a multiple of patch and pixel_stride.")


@dataclass(frozen=True)
class FlowConfig:
    """One DiT flow (stage 1 dense, stages 2 and 3 sparse).

    Attributes:
        width: token width.
        depth: transformer blocks.
        heads: attention heads.
        mlp_ratio: MLP hidden width / width.
        window: serialized-attention window (tokens); 0 = full attention.
        match_channels: width of the reduced pixel features for depth-guided feature matching.
        feature_matching: inject matched pixel features before every block (Table II "M").
        observed_init: start from x_init = m_obs * x_obs + (1 - m_obs) * eps (Table II "I");
            ignored by stage 3, which always starts from noise.
        steps: default ODE steps at sampling.
        solver: "euler" or "heun".
        time_shift: time-grid shift s of the sampler (1 = uniform), see FlowPath.time_grid.
        lora_rank: LoRA rank on the transformer's linear layers (0 = full training).
        lora_alpha: LoRA alpha (scale alpha / rank).
    """

    width: int = 128
    depth: int = 6
    heads: int = 4
    mlp_ratio: float = 4.0
    window: int = 256
    match_channels: int = 32
    feature_matching: bool = True
    observed_init: bool = True
    steps: int = 16
    solver: str = "euler"
    time_shift: float = 1.0
    lora_rank: int = 0
    lora_alpha: float = 0.0

    def __post_init__(self):
        if self.solver not in ("euler", "heun"):
            raise ConfigError(f"flow.solver must be 'euler' or 'heun', got {self.solver!r}.")
        if self.width % self.heads:
            raise ConfigError(
                f"flow.width ({self.width}) must be divisible by heads ({self.heads})."
            )


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation of one stage.

    Attributes:
        lr: peak learning rate. lr_min: final rate of the cosine schedule.
        schedule: "cosine" or "constant" (after warm-up).
        warmup: linear warm-up steps. steps: total steps of a run.
        weight_decay, betas: AdamW. grad_clip: max global gradient norm (0 = off).
        ema_decay: EMA of the weights used for evaluation.
        batch_size: scenes per step (VAE stages: scenes whose cells form the batch).
        amp: "auto" (bf16 autocast on CUDA, fp32 on CPU), "bf16" or "off".
        val_every, ckpt_every, log_every: periods [steps].
        sample_every: period [steps] of the sampled held-out figures (stages 2 and 3:
            :mod:`coda_model.validation`) on ``sample_views`` held-out views; 0 = off.
    """

    lr: float = 3e-4
    lr_min: float = 3e-5
    schedule: str = "cosine"
    warmup: int = 100
    steps: int = 2000
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.95)
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    batch_size: int = 8
    amp: str = "auto"
    val_every: int = 200
    ckpt_every: int = 200
    log_every: int = 10
    sample_every: int = 1000
    sample_views: int = 4


@dataclass(frozen=True)
class CodaConfig:
    """Everything that defines a CODA model; stored in every checkpoint."""

    name: str
    grid: GridConfig = field(default_factory=GridConfig)
    codebook: CodebookConfig = field(default_factory=CodebookConfig)
    occ_vae: OccupancyVAEConfig = field(default_factory=OccupancyVAEConfig)
    shape_vae: CellVAEConfig = field(default_factory=CellVAEConfig)
    id_vae: CellVAEConfig = field(default_factory=CellVAEConfig)
    condition: ConditionConfig = field(default_factory=ConditionConfig)
    occ_flow: FlowConfig = field(default_factory=lambda: FlowConfig(window=0))
    shape_flow: FlowConfig = field(default_factory=FlowConfig)
    id_flow: FlowConfig = field(default_factory=lambda: FlowConfig(observed_init=False))
    train_vae: TrainConfig = field(default_factory=lambda: TrainConfig(lr=1e-3, warmup=50))
    train_occ: TrainConfig = field(default_factory=TrainConfig)
    train_sparse: TrainConfig = field(
        default_factory=lambda: TrainConfig(schedule="constant", weight_decay=0.01)
    )

    @property
    def latent_resolution(self) -> int:
        """Side of the stage-1 latent grid."""
        return self.grid.coarse // self.occ_vae.patch

    def flow(self, stage: str) -> FlowConfig:
        return {"occ": self.occ_flow, "shape": self.shape_flow, "id": self.id_flow}[stage]

    def train_for(self, stage: str) -> TrainConfig:
        """TrainConfig of a stage name (vae-occ | vae-shape | vae-id | occ | shape | id)."""
        if stage.startswith("vae"):
            return self.train_vae
        return self.train_occ if stage == "occ" else self.train_sparse


STAGES = ("vae-occ", "vae-shape", "vae-id", "occ", "shape", "id")


def _tiny() -> CodaConfig:
    flow = FlowConfig(width=32, depth=2, heads=2, window=32, match_channels=8, steps=8)
    return CodaConfig(
        name="tiny",
        grid=GridConfig(coarse=16, fine=64, truncation=2.0),
        codebook=CodebookConfig(size=8),
        occ_vae=OccupancyVAEConfig(patch=4, hidden=64, mixing=1, latent_channels=4),
        shape_vae=CellVAEConfig(hidden=64, layers=1, latent_channels=8),
        id_vae=CellVAEConfig(hidden=64, layers=1, latent_channels=8),
        condition=ConditionConfig(
            image_size=32, patch=8, width=32, pixel_channels=8, pixel_stride=1
        ),
        occ_flow=dataclasses.replace(flow, window=0, width=64, heads=4),
        shape_flow=flow,
        id_flow=dataclasses.replace(flow, observed_init=False),
        train_vae=TrainConfig(
            lr=3e-3, warmup=10, steps=300, batch_size=2, ema_decay=0.9, val_every=0, ckpt_every=0
        ),
        train_occ=TrainConfig(
            lr=2e-3,
            lr_min=2e-4,
            warmup=10,
            steps=300,
            batch_size=4,
            ema_decay=0.9,
            val_every=0,
            ckpt_every=0,
        ),
        train_sparse=TrainConfig(
            lr=2e-3,
            schedule="constant",
            warmup=10,
            steps=300,
            batch_size=2,
            ema_decay=0.9,
            val_every=0,
            ckpt_every=0,
        ),
    )


def _cpu() -> CodaConfig:
    return CodaConfig(name="cpu")


def _paper() -> CodaConfig:
    flow = FlowConfig(
        width=1024,
        depth=24,
        heads=16,
        window=4096,
        match_channels=128,
        steps=25,
        time_shift=3.0,
        lora_rank=64,
        lora_alpha=128.0,
    )
    return CodaConfig(
        name="paper",
        grid=GridConfig(coarse=64, fine=512, truncation=4.0),
        codebook=CodebookConfig(size=32),
        occ_vae=OccupancyVAEConfig(patch=4, hidden=512, mixing=3, latent_channels=8),
        shape_vae=CellVAEConfig(hidden=1024, layers=3, latent_channels=32),
        id_vae=CellVAEConfig(hidden=1024, layers=3, latent_channels=32),
        condition=ConditionConfig(
            image_size=518,
            patch=14,
            width=1024,
            pixel_channels=384,
            pixel_stride=2,
            image_encoder="dinov2",
            dino_model="dinov2_vitl14_reg",
        ),
        occ_flow=dataclasses.replace(flow, window=0),
        shape_flow=flow,
        id_flow=dataclasses.replace(flow, observed_init=False),
        train_vae=TrainConfig(
            lr=1e-4,
            warmup=1000,
            steps=200_000,
            batch_size=16,
            ema_decay=0.9999,
            val_every=5000,
            ckpt_every=5000,
        ),
        train_occ=TrainConfig(
            lr=3e-5,
            lr_min=3e-6,
            schedule="cosine",
            warmup=1000,
            steps=200_000,
            weight_decay=0.0,
            batch_size=16,
            ema_decay=0.9999,
            val_every=5000,
            ckpt_every=5000,
        ),
        train_sparse=TrainConfig(
            lr=1e-4,
            schedule="constant",
            warmup=1000,
            steps=200_000,
            weight_decay=0.01,
            batch_size=8,
            ema_decay=0.9999,
            val_every=5000,
            ckpt_every=5000,
        ),
    )


#: Table II grounding ablations: (stage-1 init, stage-1 matching, stage-2 init, stage-2 and
#: stage-3 matching). Matching ablations apply to all three stages.
ABLATIONS: dict[str, tuple[bool, bool, bool, bool]] = {
    "no-matching": (True, False, True, False),
    "genrecon": (False, True, False, True),  # GenRecon-style: matching, no initialisation
    "points3d": (True, False, False, False),  # Points-to-3D-style: coarse-only init
    "neither": (False, False, False, False),  # plain RGB-D-conditioned flows
}


def with_ablation(cfg: CodaConfig, variant: str) -> CodaConfig:
    """``cfg`` with the grounding switches of a Table II variant (name ``<cfg>-<variant>``)."""
    if variant not in ABLATIONS:
        raise ConfigError(
            f"Ablation {variant!r} does not exist. Available ablations: {sorted(ABLATIONS)}"
        )
    i1, m1, i2, m23 = ABLATIONS[variant]
    r = dataclasses.replace
    return r(
        cfg,
        name=f"{cfg.name}-{variant}",
        occ_flow=r(cfg.occ_flow, observed_init=i1, feature_matching=m1),
        shape_flow=r(cfg.shape_flow, observed_init=i2, feature_matching=m23),
        id_flow=r(cfg.id_flow, feature_matching=m23),
    )


CONFIGS: dict[str, typing.Callable[[], CodaConfig]] = {
    "tiny": _tiny,
    "cpu": _cpu,
    "paper": _paper,
    **{f"cpu-{v}": (lambda v=v: with_ablation(_cpu(), v)) for v in ABLATIONS},
}


def available_configs() -> list[str]:
    return sorted(CONFIGS)


def get_config(name: str) -> CodaConfig:
    """Look up a named config. Raises ConfigError listing the valid names."""
    if name not in CONFIGS:
        raise ConfigError(
            f"Config {name!r} does not exist. Available configs: {available_configs()}"
        )
    return CONFIGS[name]()


def config_to_dict(cfg) -> dict:
    return dataclasses.asdict(cfg)


def config_from_dict(d: dict, cls=CodaConfig):
    """Rebuild a (nested) frozen dataclass from :func:`config_to_dict` output."""
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name not in d:
            continue
        v, tp = d[f.name], hints[f.name]
        if dataclasses.is_dataclass(tp):
            v = config_from_dict(v, tp)
        elif typing.get_origin(tp) is tuple:
            v = tuple(v)
        kwargs[f.name] = v
    unknown = set(d) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ConfigError(f"Unknown fields {sorted(unknown)} for {cls.__name__}.")
    return cls(**kwargs)
