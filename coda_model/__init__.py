"""CODA: depth-aligned scene completion and object decomposition from one RGB-D image.

Three grounded flows sampled in order, p(Omega, Z, A | O) = p(Omega | O) p(Z | Omega, O)
p(A | Z, O), over frozen autoencoders; see :class:`coda_model.pipeline.CodaPipeline`.
"""

import importlib.util as _util

# torch and safetensors come with the coda extra; say so at once instead of a bare
# ModuleNotFoundError deep in a submodule (looks for them without importing them)
_missing = [m for m in ("torch", "safetensors") if _util.find_spec(m) is None]
if _missing:
    raise ImportError(
        f'coda_model needs the coda extra: pip install -e ".[coda]" '
        f"({', '.join(_missing)} not installed).",
        name=_missing[0],
    )

from coda_model.configs import CodaConfig, available_configs, get_config

__all__ = ["CodaConfig", "available_configs", "get_config"]
