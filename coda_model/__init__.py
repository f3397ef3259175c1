"""CODA: depth-aligned scene completion and object decomposition from one RGB-D image.

Three grounded flows sampled in order, p(Omega, Z, A | O) = p(Omega | O) p(Z | Omega, O)
p(A | Z, O), over frozen autoencoders; see :class:`coda_model.pipeline.CodaPipeline`.
"""

from coda_model.configs import CodaConfig, available_configs, get_config

__all__ = ["CodaConfig", "available_configs", "get_config"]
