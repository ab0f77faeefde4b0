"""Ablation decoders of the paper's "Decoding Avoidance Behaviour From Raw Event Data" (§8.4).

* **Raw events:** the SNN input event image ``|I_e| > 0`` (float, 120×160) is resized
  **bilinearly** to the output grid (OpenCV ``INTER_LINEAR``, the half-pixel-centre convention of
  ``cv2.resize``); cells with a value above ``threshold`` (Flag A19: > 0 by default, 0.5 the
  alternative) are obstacle points. Bilinear downscaling by ≈ 9× samples only the four source
  pixels around each cell centre, which is what a plain ``cv2.resize`` does; that sparsity is
  part of the ablation.
* **Random events:** an event image with the same number of event pixels at uniformly random
  positions (without replacement), then processed as raw events.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["random_event_image", "raw_event_activation"]


def raw_event_activation(image: NDArray[np.int8], out_hw: tuple[int, int]) -> NDArray[np.float32]:
    """Resize ``|image| > 0`` bilinearly to ``out_hw``.

    Args:
        image: int8 event image, shape (H, W).
        out_hw: output grid (rows, cols), e.g. (13, 18).

    Returns:
        float32 (rows, cols) values in [0, 1].
    """
    import cv2

    m = (np.asarray(image) != 0).astype(np.float32)
    out = cv2.resize(m, (int(out_hw[1]), int(out_hw[0])), interpolation=cv2.INTER_LINEAR)
    return np.clip(np.asarray(out, np.float32), 0.0, 1.0)


def random_event_image(image: NDArray[np.int8], rng: np.random.Generator) -> NDArray[np.int8]:
    """Return an image with as many ON event pixels as ``image`` has events, placed uniformly.

    Args:
        image: int8 event image, shape (H, W).
        rng: generator of the ablation.

    Returns:
        int8 (H, W) with ``count_nonzero(image)`` pixels set to +1.
    """
    img = np.asarray(image)
    n = int(np.count_nonzero(img))
    out = np.zeros(img.size, np.int8)
    out[rng.choice(img.size, size=n, replace=False)] = 1
    return out.reshape(img.shape)
