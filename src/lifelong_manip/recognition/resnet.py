"""Optional ResNet50 (ImageNet) features, as in the paper, via torchvision."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from .features import check_images, l2_normalize

__all__ = ["ResNet50Extractor", "find_resnet50_weights"]

logger = logging.getLogger(__name__)

_HINT = (
    "pip install torch torchvision, then put the ImageNet weights file "
    "resnet50-*.pth (e.g. resnet50-11ad3fa6.pth from "
    "https://download.pytorch.org/models/) in ~/.cache/torch/hub/checkpoints/ "
    "or pass weights='/path/to/resnet50.pth'"
)


def find_resnet50_weights() -> Path | None:
    """The first ``resnet50-*.pth`` in the torch hub cache, or None."""
    home = Path(os.environ.get("TORCH_HOME", Path.home() / ".cache" / "torch"))
    found = sorted((home / "hub" / "checkpoints").glob("resnet50-*.pth"))
    return found[0] if found else None


class ResNet50Extractor:
    """Global-average-pooled ResNet50 features (D = 2048), L2-normalised.

    Nothing is downloaded: the ImageNet weights must already be on disk.

    Parameters
    ----------
    weights : str or Path, optional
        A ``.pth`` state dict; None looks in the torch hub cache
        (:func:`find_resnet50_weights`); ``"random"`` uses untrained weights
        (tests only).
    device : str
        Torch device.
    batch_size : int
        Crops per forward pass.

    Raises
    ------
    ImportError
        If torch / torchvision are not installed.
    FileNotFoundError
        If no weights are found.
    """

    input_size = 224
    name = "resnet50_imagenet"

    def __init__(
        self, weights: str | Path | None = None, device: str = "cpu", batch_size: int = 32
    ) -> None:
        try:
            import torch
            import torchvision
        except ImportError as err:
            raise ImportError(f"ResNet50Extractor needs torchvision: {_HINT}") from err
        model = torchvision.models.resnet50(weights=None)
        if weights == "random":
            self.name = "resnet50_random"
        else:
            path = Path(weights) if weights is not None else find_resnet50_weights()
            if path is None or not path.exists():
                raise FileNotFoundError(f"no ResNet50 ImageNet weights found: {_HINT}")
            model.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
            logger.info("ResNet50 weights from %s", path)
        model.fc = torch.nn.Identity()
        self._torch = torch
        self._model = model.eval().to(device)
        self._device = device
        self.batch_size = int(batch_size)
        self._mean = np.array([0.485, 0.456, 0.406], np.float32)
        self._std = np.array([0.229, 0.224, 0.225], np.float32)

    def extract(self, images: np.ndarray) -> np.ndarray:
        """Features ``(N, 2048) float32`` of crops ``(N, H, W, 3) uint8``."""
        import cv2

        images = check_images(images)
        s = self.input_size
        out = []
        for start in range(0, len(images), self.batch_size):
            batch = [
                cv2.resize(im, (s, s), interpolation=cv2.INTER_LINEAR)
                for im in images[start : start + self.batch_size]
            ]
            x = (np.stack(batch).astype(np.float32) / 255.0 - self._mean) / self._std
            t = self._torch.from_numpy(x.transpose(0, 3, 1, 2).copy()).to(self._device)
            with self._torch.no_grad():
                out.append(self._model(t).cpu().numpy())
        return l2_normalize(np.concatenate(out))
