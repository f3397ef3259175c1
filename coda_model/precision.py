"""The number format the flows run in when sampling: float32, or bfloat16 where the hardware
computes it natively (CUDA; CPUs with AVX512-BF16 or AMX), the ODE state staying float32.

``resolve_precision("auto", device)`` picks bf16 on CUDA and on such CPUs, fp32 elsewhere (on
a CPU without bf16 instructions bf16 is emulated and slower). Outputs then differ between a
bf16 and an fp32 machine by the rounding of the network's products (bf16 keeps 8 bits of
mantissa); on one machine the same seed still gives the same output.
"""

from __future__ import annotations

import functools
from pathlib import Path

PRECISIONS = ("auto", "fp32", "bf16")


@functools.lru_cache(maxsize=1)
def cpu_has_bf16() -> bool:
    """True when the CPU has bf16 instructions (``avx512_bf16`` or ``amx_bf16`` among the flags
    of ``/proc/cpuinfo``); False where that file does not say (not Linux)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return bool({"avx512_bf16", "amx_bf16"} & flags)
    return False


def resolve_precision(precision: str, device: str = "cpu") -> str:
    """``"fp32"`` or ``"bf16"`` for ``precision`` in :data:`PRECISIONS` on ``device``."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision {precision!r}: choose one of {', '.join(PRECISIONS)}.")
    if precision != "auto":
        return precision
    cuda = str(device).startswith("cuda")
    return "bf16" if cuda or cpu_has_bf16() else "fp32"
