"""Object recognition (the paper's first stage): crops, features, clustering, queries.

An object's crop (by its mask) is turned by 8 rotations; each rotation's feature
is compared by cosine distance with the K cluster centres of every remembered
object; the nearest one under ``delta`` is the answer, else the object is novel.
"""

from .ablation import SequenceScore, ablate, calibrate_delta, replay_sequence, score_grid
from .cli import add_ablate_parser
from .clustering import ObjectFeatures
from .crop import crop_object, object_pixels, rotations
from .features import (
    ColorTextureExtractor,
    FeatureExtractor,
    LabHistogramExtractor,
    l2_normalize,
)
from .recognizer import (
    COLOR_TEXTURE_DELTA,
    DEFAULT_DELTA,
    N_ROTATIONS,
    RESNET_DELTA,
    RecognitionResult,
    Recognizer,
    default_delta,
)
from .recording import Recording, load_recording, save_recording
from .resnet import ResNet50Extractor, find_resnet50_weights

__all__ = [
    "COLOR_TEXTURE_DELTA",
    "DEFAULT_DELTA",
    "N_ROTATIONS",
    "RESNET_DELTA",
    "ColorTextureExtractor",
    "FeatureExtractor",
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
