"""Observation encoders: image (trained CNN or frozen DINO), point map, instance mask."""

from coda_model.encoders.condition import Condition, ConditionEncoder, ObservationBatch

__all__ = ["Condition", "ConditionEncoder", "ObservationBatch"]
