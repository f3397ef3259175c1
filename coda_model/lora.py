"""LoRA (Hu et al. 2022) on the transformer's linear layers, base weights frozen.

``apply_lora(module, rank, alpha)`` replaces every ``nn.Linear`` inside the transformer blocks by
a :class:`LoRALinear` whose output is ``W x + b + (alpha / rank) * B A x`` with A (rank, in)
Gaussian and B (out, rank) zero-initialised, so the wrapped model computes exactly the base
function until it is trained. Everything else (conditioning adapters, feature-matching
projections, input/output layers) stays trainable, as in the paper's "LoRA and adapters".
"""

from __future__ import annotations

import math

import torch
from torch import nn


class LoRALinear(nn.Module):
    """A frozen ``nn.Linear`` plus a trainable low-rank update."""

    def __init__(self, base: nn.Linear, rank: int, alpha: float):
        super().__init__()
        self.base = base
        self.base.requires_grad_(False)
        self.rank = rank
        self.scale = alpha / rank
        self.lora_A = nn.Parameter(torch.empty(rank, base.in_features))
        self.lora_B = nn.Parameter(torch.zeros(base.out_features, rank))
        nn.init.kaiming_uniform_(self.lora_A, a=math.sqrt(5))

    @property
    def in_features(self) -> int:
        return self.base.in_features

    @property
    def out_features(self) -> int:
        return self.base.out_features

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.base(x) + self.scale * ((x @ self.lora_A.t()) @ self.lora_B.t())

    def merged(self) -> nn.Linear:
        """A plain Linear with the update folded into the weight."""
        lin = nn.Linear(
            self.base.in_features, self.base.out_features, bias=self.base.bias is not None
        )
        with torch.no_grad():
            lin.weight.copy_(self.base.weight + self.scale * self.lora_B @ self.lora_A)
            if self.base.bias is not None:
                lin.bias.copy_(self.base.bias)
        return lin


def apply_lora(model: nn.Module, rank: int, alpha: float, scope: str = "backbone") -> int:
    """Wrap the Linear layers of ``model.<scope>`` in LoRA; freeze the rest of that scope.

    Returns the number of wrapped layers.
    """
    root = getattr(model, scope)
    root.requires_grad_(False)
    count = 0
    for name, mod in list(root.named_modules()):
        for child_name, child in list(mod.named_children()):
            if isinstance(child, nn.Linear):
                setattr(mod, child_name, LoRALinear(child, rank, alpha))
                count += 1
    return count


def merge_lora(model: nn.Module) -> nn.Module:
    """Replace every LoRALinear by its merged Linear (in place); returns the model."""
    for mod in list(model.modules()):
        for name, child in list(mod.named_children()):
            if isinstance(child, LoRALinear):
                setattr(mod, name, child.merged())
    return model


def trainable_parameters(model: nn.Module) -> list[nn.Parameter]:
    return [p for p in model.parameters() if p.requires_grad]
