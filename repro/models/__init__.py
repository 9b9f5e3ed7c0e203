"""Torch models of the paper (pure ``nn.Module``s), their losses, the padded reference path and Grad-CAM.

See docs/models.md for layer sizes and which defaults follow the paper and which the official code.
"""

from repro.models.baselines import SequencePoolingClassifier, SingleImageClassifier, pool_steps
from repro.models.earlier import (
    EarlierCountingOnlyModel,
    EarlierEmbodiedModel,
    EarlierSingleImageClassifier,
    EarlierVisualOnlyModel,
)
from repro.models.embodied import (
    EmbodiedCountingModel,
    EmbodiedOutput,
    ModalityGate,
    StackedLSTM,
    refused_setting,
)
from repro.models.encoders import (
    CONV_LAYERS,
    PretrainedWeightsInvalid,
    PretrainedWeightsMissing,
    VisualEncoder,
    default_weights_path,
    load_alexnet_features_state_dict,
    load_imagenet_weights,
)
from repro.models.gradcam import (
    GradCAMResult,
    embodied_gradcam,
    embodied_gradcam_all_steps,
    gradcam_heatmap,
    overlay_heatmap,
    sequence_pooling_gradcam,
    single_image_gradcam,
)
from repro.models.losses import (
    embodied_losses,
    final_frame_index,
    sequence_pooling_losses,
    single_image_losses,
)
from repro.models.reference import (
    padded_images,
    reference_embodied_forward,
    reference_sequence_pooling_forward,
    reference_single_image_frame_losses,
    synthetic_batch,
)

__all__ = [
    "CONV_LAYERS",
    "EarlierCountingOnlyModel",
    "EarlierEmbodiedModel",
    "EarlierSingleImageClassifier",
    "EarlierVisualOnlyModel",
    "EmbodiedCountingModel",
    "EmbodiedOutput",
    "GradCAMResult",
    "ModalityGate",
    "PretrainedWeightsInvalid",
    "PretrainedWeightsMissing",
    "SequencePoolingClassifier",
    "SingleImageClassifier",
    "StackedLSTM",
    "VisualEncoder",
    "default_weights_path",
    "embodied_gradcam",
    "embodied_gradcam_all_steps",
    "embodied_losses",
    "final_frame_index",
    "gradcam_heatmap",
    "load_alexnet_features_state_dict",
    "load_imagenet_weights",
    "overlay_heatmap",
    "padded_images",
    "pool_steps",
    "reference_embodied_forward",
    "reference_sequence_pooling_forward",
    "reference_single_image_frame_losses",
    "refused_setting",
    "sequence_pooling_gradcam",
    "sequence_pooling_losses",
    "single_image_gradcam",
    "single_image_losses",
    "synthetic_batch",
]
