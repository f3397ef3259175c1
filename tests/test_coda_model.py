"""Model pieces: pixel-to-voxel scatter, per-block injection, serialization, LoRA, checkpoints."""

import json

import pytest
import torch

from coda_model.checkpoint import load_checkpoint, save_checkpoint
from coda_model.configs import available_configs, config_from_dict, config_to_dict, get_config
from coda_model.errors import CheckpointError, ConfigError
from coda_model.flows.feature_matching import FeatureInjector, scatter_to_tokens, site_lookup
from coda_model.flows.shape_flow import ShapeFlow
from coda_model.flows.sparse_transformer import (
    SelfAttention,
    gather_tokens,
    morton_code,
    scatter_tokens,
    serialization_order,
)
from coda_model.lora import LoRALinear, apply_lora, merge_lora
from coda_model.models import build_model, load_model

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_config_registry_round_trip():
    assert {"tiny", "cpu", "paper"} <= set(available_configs())
    for name in available_configs():
        cfg = get_config(name)
        assert config_from_dict(json.loads(json.dumps(config_to_dict(cfg)))) == cfg
    with pytest.raises(ConfigError, match="Available configs"):
        get_config("huge")
    p = get_config("paper")
    assert (p.grid.coarse, p.grid.fine, p.shape_vae.latent_channels) == (64, 512, 32)
    assert (p.occ_flow.lora_rank, p.occ_flow.lora_alpha) == (64, 128.0)


def test_scatter_hand_computed():
    """R = 2 over [-0.5, 0.5]^3: voxel (i, j, k) holds points with sign pattern of coordinates."""
    pts = torch.tensor(
        [
            [
                [-0.25, -0.25, -0.25],  # voxel (0,0,0)
                [-0.1, -0.4, -0.2],  # voxel (0,0,0)
                [0.25, 0.25, 0.25],  # voxel (1,1,1)
                [0.25, -0.25, 0.25],  # voxel (1,0,1): not a token -> dropped
                [0.9, 0.0, 0.0],  # outside B -> dropped
                [0.2, 0.2, 0.2],
            ]
        ]
    )  # voxel (1,1,1) but invalid depth
    valid = torch.tensor([[True, True, True, True, True, False]])
    feats = torch.tensor(
        [[[1.0, 0.0], [3.0, 2.0], [5.0, 5.0], [7.0, 7.0], [9.0, 9.0], [100.0, 100.0]]]
    )
    coords = torch.tensor([[[1, 1, 1], [0, 0, 0], [0, 1, 0]]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    table = site_lookup(coords, mask, 2)
    mean, count = scatter_to_tokens(pts, valid, feats, 2, table, 3)
    torch.testing.assert_close(count, torch.tensor([[1.0, 2.0, 0.0]]))
    torch.testing.assert_close(mean, torch.tensor([[[5.0, 5.0], [2.0, 1.0], [0.0, 0.0]]]))
    # dense grid: token index = linear voxel index
    _mean_d, count_d = scatter_to_tokens(pts, valid, feats, 2, None, 8)
    assert count_d[0].tolist() == [2, 0, 0, 0, 0, 1, 0, 1]  # (0,0,0), (1,0,1)=5, (1,1,1)=7


def test_injection_reaches_only_matched_tokens():
    torch.manual_seed(0)
    inj = FeatureInjector(pixel_channels=4, match_channels=3, width=8, depth=2)
    pts = torch.tensor([[[-0.3, -0.3, -0.3], [0.3, 0.3, 0.3]]])
    feats = torch.randn(1, 2, 4)
    matched = inj.match(pts, torch.ones(1, 2, dtype=torch.bool), feats, 2, None, 8)
    x = torch.randn(1, 8, 8)
    for block in range(2):
        y = inj(block, x, matched)
        changed = (y - x).abs().sum(-1)[0] > 0
        assert changed.tolist() == [True, False, False, False, False, False, False, True]
    assert not torch.allclose(inj(0, x, matched), inj(1, x, matched))  # block-specific


def test_morton_serialization_and_window_attention_padding():
    c = torch.tensor([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    assert morton_code(c).tolist() == [0, 1, 2, 4, 7]
    coords = torch.randint(0, 16, (2, 40, 3))
    mask = torch.ones(2, 40, dtype=torch.bool)
    mask[1, 25:] = False
    order = serialization_order(coords, mask)
    assert not mask[1][order[1, :25]].logical_not().any()  # valid first
    x = torch.randn(2, 40, 6)
    torch.testing.assert_close(scatter_tokens(gather_tokens(x, order), order), x)
    attn = SelfAttention(8, 2)
    h = torch.randn(2, 40, 8)
    for shift in (0, 4):
        out = attn(h, mask, window=8, shift=shift)
        assert torch.isfinite(out).all()
    # a token's output depends only on its own window
    out = attn(h, None, window=8)
    h2 = h.clone()
    h2[:, 20] += 1.0  # window 2 (tokens 16..23)
    out2 = attn(h2, None, window=8)
    diff = (out2 - out).abs().sum(-1)[0] > 1e-6
    assert diff[16:24].all() and not diff[:16].any() and not diff[24:].any()


def test_sparse_flow_ignores_padding():
    cfg = get_config("tiny")
    torch.manual_seed(0)
    flow = ShapeFlow(cfg).eval()
    for p in flow.final.parameters():  # non-zero head so outputs are informative
        torch.nn.init.normal_(p, std=0.1)
    from coda_model.encoders.condition import ObservationBatch

    s = cfg.condition.image_size
    obs = ObservationBatch(
        torch.rand(1, 3, s, s), torch.rand(1, 3, s, s) - 0.5, torch.ones(1, 1, s, s)
    )
    coords = torch.randint(0, 16, (1, 30, 3))
    x = torch.randn(1, 30, 8)
    t = torch.tensor([0.3])
    with torch.no_grad():
        ref = flow(x[:, :20], t, flow.prepare(obs, coords[:, :20], torch.ones(1, 20, dtype=bool)))
        mask = torch.zeros(1, 30, dtype=torch.bool)
        mask[:, :20] = True
        xp = x.clone()
        xp[:, 20:] = 1e3
        out = flow(xp, t, flow.prepare(obs, coords, mask))
    torch.testing.assert_close(out[:, :20], ref, rtol=1e-4, atol=1e-5)
    assert (out[:, 20:] == 0).all()


def test_lora_leaves_base_weights_unchanged():
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = build_model("shape", cfg)
    base = {k: v.clone() for k, v in model.backbone.state_dict().items()}
    n = apply_lora(model, rank=4, alpha=8.0)
    assert n > 0
    lora_params = [p for nme, p in model.named_parameters() if "lora_" in nme]
    assert lora_params and all(p.requires_grad for p in lora_params)
    assert not any(
        p.requires_grad for nme, p in model.backbone.named_parameters() if "lora_" not in nme
    )
    opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-2)
    lin = next(m for m in model.modules() if isinstance(m, LoRALinear))
    x = torch.randn(5, lin.base.in_features)
    for _ in range(3):
        loss = lin(x).pow(2).mean() + sum(p.pow(2).sum() for p in model.final.parameters())
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = model.backbone.state_dict()
    for k, v in base.items():
        key = (
            k
            if k in after
            else (k.replace(".weight", ".base.weight").replace(".bias", ".base.bias"))
        )
        torch.testing.assert_close(after[key], v)
    assert lin.lora_B.abs().sum() > 0  # the adapter did train
    merged = merge_lora(lin)
    torch.testing.assert_close(merged(x), lin(x), rtol=1e-5, atol=1e-6)


def test_checkpoint_round_trip_and_corruption(tmp_path):
    cfg = get_config("tiny")
    torch.manual_seed(0)
    model = build_model("vae-shape", cfg)
    save_checkpoint(
        tmp_path / "vae-shape",
        "vae-shape",
        cfg,
        model.state_dict(),
        model.state_dict(),
        {"step": 3},
    )
    loaded = load_model(tmp_path / "vae-shape", "vae-shape", cfg)
    for k, v in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v)
    c2, _, meta = load_checkpoint(tmp_path / "vae-shape", "vae-shape")
    assert c2 == cfg and meta["step"] == 3
    with pytest.raises(CheckpointError, match="expected 'occ'"):
        load_checkpoint(tmp_path / "vae-shape", "occ")
    w = tmp_path / "vae-shape" / "ema.safetensors"
    data = bytearray(w.read_bytes())
    data[-1] ^= 0xFF
    w.write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match="ema.safetensors.*train --stage vae-shape"):
        load_checkpoint(tmp_path / "vae-shape", "vae-shape")
    with pytest.raises(CheckpointError, match="missing"):
        load_checkpoint(tmp_path / "nothing", "occ")


def test_table2_ablation_configs():
    from coda_model.configs import ABLATIONS, with_ablation

    base = get_config("cpu")
    for variant, (i1, m1, i2, m23) in ABLATIONS.items():
        c = get_config(f"cpu-{variant}")
        assert c == with_ablation(base, variant) and c.grid == base.grid
        assert (c.occ_flow.observed_init, c.occ_flow.feature_matching) == (i1, m1)
        assert (c.shape_flow.observed_init, c.shape_flow.feature_matching) == (i2, m23)
        assert c.id_flow.feature_matching == m23 and not c.id_flow.observed_init
    with pytest.raises(ConfigError, match="Available ablations"):
        with_ablation(base, "nothing")


def test_ema_decay_warms_up_so_short_runs_leave_the_initialisation():
    from coda_model.train import EMA

    model = torch.nn.Linear(3, 1, bias=False)
    torch.nn.init.zeros_(model.weight)
    ema = EMA(model, decay=0.999)
    assert ema.decay_at(0) == pytest.approx(0.1)
    assert ema.decay_at(10_000) == pytest.approx(0.999)
    with torch.no_grad():
        model.weight.fill_(1.0)  # the trained weights jump away from the zero initialisation
    for t in range(400):
        ema.update(model, t)
    # a constant 0.999 would leave 1 - 0.999**400 = 0.33 of the way; the warm-up follows closely
    assert float(ema.model.weight.min()) > 0.99


def test_recover_checkpoint_rolls_back_an_interrupted_swap(tmp_path):
    from coda_model.train import recover_checkpoint

    out = tmp_path / "occ"
    old = tmp_path / ".occ.old-123"
    old.mkdir()
    (old / "config.json").write_text("{}")
    (tmp_path / ".occ.tmp-123").mkdir()  # a half-written new checkpoint
    recover_checkpoint(out)  # killed between the two renames: OUT is missing
    assert (out / "config.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["occ"]
    new_old = tmp_path / ".occ.old-456"
    new_old.mkdir()
    recover_checkpoint(out)  # OUT present: a leftover old folder is only removed
    assert (out / "config.json").exists() and not new_old.exists()
