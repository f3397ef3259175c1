"""Synthetic cluttered-scene generator: settled table, shelf and container scenes with ground truth.

Pipeline (one file per stage): ``layouts`` (environment) -> ``families`` / ``mesh_library`` /
``objects`` (what is placed) -> ``placement`` (initial poses) -> ``physics`` / ``scene``
(MuJoCo settling, rejection) -> ``cameras`` / ``views`` (rendering, masks) -> ``sensor`` (depth
noise) -> ``occupancy`` / ``writer`` (ground truth on disk) -> ``ground_truth`` (reading it back).
``dataset`` runs many scenes (shards, workers, resume); ``cli`` is ``real2sim synth``.
"""
