"""CODA: depth-aligned scene completion and object decomposition from one RGB-D image.

Three grounded flows sampled in order, p(Omega, Z, A | O) = p(Omega | O) p(Z | Omega, O)
p(A | Z, O), over frozen autoencoders; see :class:`coda_model.pipeline.CodaPipeline`.
"""

# The configs are plain Python and import without the coda extra (the coda backend registers
# without torch); the networks, training and sampling need torch and safetensors, and the
# commands that use them (`real2sim train|sample|export`, `--backend coda`) name the extra when
# they are missing, before importing them.
from coda_model.configs import CodaConfig, available_configs, get_config

__all__ = ["CodaConfig", "available_configs", "get_config"]
