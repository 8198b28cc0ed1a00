"""PointZero reference model: 3D point track completion with a diffusion transformer.

    >>> from reference_model import ModelConfig, PointZero
    >>> model = PointZero(ModelConfig(size="small"))

Modules: :mod:`~reference_model.model` (the network), :mod:`~reference_model.vision`
and :mod:`~reference_model.dinov2` (visual tokens), :mod:`~reference_model.objectives`
(losses and sampler), :mod:`~reference_model.train` (``pz train``),
:mod:`~reference_model.entry` (benchmark entries), :mod:`~reference_model.lora` and
:mod:`~reference_model.posttrain` (post-training recipes). See docs/reference_model.md.
"""

from reference_model.config import (
    SIZES,
    DataConfig,
    ModelConfig,
    ObjectiveConfig,
    OptimConfig,
    PostTrainConfig,
    TrainConfig,
    resolve_model_config,
)
from reference_model.model import Context, PointZero

__all__ = ["SIZES", "Context", "DataConfig", "ModelConfig", "ObjectiveConfig", "OptimConfig",
           "PointZero", "PostTrainConfig", "TrainConfig", "resolve_model_config"]
