"""Object recognition (the paper's first stage): crops, features, clustering, queries.

An object's crop (by its mask) is turned by 8 rotations; each rotation's feature
(default: :class:`ColorShapeSizeExtractor`, colour, silhouette and metric size,
the size from the depth image)
is compared by cosine distance with the K cluster centres of every remembered
object; the nearest one under ``delta`` is the answer, else the object is novel.
"""

from .ablation import SequenceScore, ablate, calibrate_delta, replay_sequence, score_grid
from .cli import add_ablate_parser
from .clustering import ObjectFeatures
from .crop import crop_object, crop_scale, object_pixels, rotations
from .features import (
    ColorTextureExtractor,
    ConcatExtractor,
    FeatureExtractor,
    HueHistogramExtractor,
    LabHistogramExtractor,
    l2_normalize,
)
from .recognizer import (
    COLOR_TEXTURE_DELTA,
    DEFAULT_DELTA,
    LAB_HISTOGRAM_DELTA,
    MIN_MASK_PIXELS,
    N_ROTATIONS,
    RESNET_DELTA,
    SHAPE_SIZE_DELTA,
    RecognitionResult,
    Recognizer,
    default_delta,
)
from .recording import Recording, load_recording, save_recording
from .resnet import ResNet50Extractor, find_resnet50_weights
from .shape_color import MIN_OBJECT_PIXELS, ColorShapeSizeExtractor

__all__ = [
    "COLOR_TEXTURE_DELTA",
    "DEFAULT_DELTA",
    "LAB_HISTOGRAM_DELTA",
    "MIN_MASK_PIXELS",
    "MIN_OBJECT_PIXELS",
    "N_ROTATIONS",
    "RESNET_DELTA",
    "SHAPE_SIZE_DELTA",
    "ColorShapeSizeExtractor",
    "ColorTextureExtractor",
    "ConcatExtractor",
    "FeatureExtractor",
    "HueHistogramExtractor",
    "LabHistogramExtractor",
    "ObjectFeatures",
    "RecognitionResult",
    "Recognizer",
    "Recording",
    "ResNet50Extractor",
    "SequenceScore",
    "ablate",
    "add_ablate_parser",
    "calibrate_delta",
    "crop_object",
    "crop_scale",
    "default_delta",
    "find_resnet50_weights",
    "l2_normalize",
    "load_recording",
    "object_pixels",
    "replay_sequence",
    "rotations",
    "save_recording",
    "score_grid",
]
