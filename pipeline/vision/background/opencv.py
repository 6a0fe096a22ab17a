"""OpenCV's background subtractors behind this package's interface: the baselines.

- :class:`MOG2Subtractor`, :class:`KNNSubtractor` — OpenCV's Gaussian-mixture (Zivkovic
  2004/2006) and K-nearest-neighbour subtractors, with their shadow detection on (shadow counts
  as background).
- :class:`GSOCSubtractor` — opencv-contrib's ``bgsegm`` GSOC subtractor (sample-based, no shadow
  class).

They learn from background frames in :meth:`~.base.BackgroundSubtractor.fit` and then label new
frames in :meth:`~.base.BackgroundSubtractor.apply` while barely adapting (``learning_rate``,
1e-4 by default), so that they compare with Horprasert's method on the same footing.

Frames are ``(H, W, 3)`` ``uint8`` BGR, as read by :mod:`pipeline.vision.video`.
"""

from __future__ import annotations

from abc import abstractmethod

import cv2
import numpy as np

from ...errors import InputError
from .base import BackgroundSubtractor
from .cleanup import MaskCleanup


class _OpenCVSubtractor(BackgroundSubtractor):
    """An OpenCV ``BackgroundSubtractor`` behind this package's interface.

    :meth:`fit` feeds the background frames with OpenCV's automatic learning rate; :meth:`apply`
    runs with ``learning_rate``. The default, 1e-4, keeps the model practically as learnt; it
    is not 0 because OpenCV's KNN derives its sample-update periods from ``log(1 − rate)`` and,
    measured on the Wallflower data, misses most of the person at exactly 0 (F1 0.26 vs 0.99).
    OpenCV's shadow value (127) counts as background.
    """

    def __init__(self, learning_rate: float, cleanup: MaskCleanup):
        super().__init__(cleanup)
        if not 0 <= learning_rate <= 1:
            raise InputError("learning_rate", f"expected a rate between 0 and 1, got {learning_rate}")
        self.learning_rate = learning_rate
        self._model = None

    @abstractmethod
    def _create(self):
        """A fresh OpenCV model."""

    def _fit(self, frames: np.ndarray) -> None:
        self._model = self._create()
        for frame in frames:
            self._model.apply(frame, learningRate=-1)

    def _raw_mask(self, frame: np.ndarray) -> np.ndarray:
        return self._model.apply(frame, learningRate=self.learning_rate) == 255


class MOG2Subtractor(_OpenCVSubtractor):
    """OpenCV ``createBackgroundSubtractorMOG2`` (Zivkovic's adaptive Gaussian mixture).

    Parameters
    ----------
    history : frames the model remembers.
    var_threshold : squared Mahalanobis distance beyond which a pixel is foreground.
    detect_shadows : mark shadows (then counted as background).
    learning_rate : model update rate in :meth:`apply` (0 = frozen; see :class:`_OpenCVSubtractor`).
    """

    def __init__(self, history: int = 500, var_threshold: float = 16.0, detect_shadows: bool = True,
                 learning_rate: float = 1e-4, cleanup: MaskCleanup = MaskCleanup()):
        super().__init__(learning_rate, cleanup)
        self.history, self.var_threshold, self.detect_shadows = history, var_threshold, detect_shadows

    def _create(self):
        return cv2.createBackgroundSubtractorMOG2(self.history, self.var_threshold, self.detect_shadows)


class KNNSubtractor(_OpenCVSubtractor):
    """OpenCV ``createBackgroundSubtractorKNN`` (Zivkovic & van der Heijden's K nearest neighbours).

    Parameters
    ----------
    history : frames the model remembers.
    dist2_threshold : squared colour distance within which a sample matches.
    detect_shadows : mark shadows (then counted as background).
    learning_rate : model update rate in :meth:`apply` (0 = frozen; see :class:`_OpenCVSubtractor`).
    """

    def __init__(self, history: int = 500, dist2_threshold: float = 400.0, detect_shadows: bool = True,
                 learning_rate: float = 1e-4, cleanup: MaskCleanup = MaskCleanup()):
        super().__init__(learning_rate, cleanup)
        self.history, self.dist2_threshold, self.detect_shadows = history, dist2_threshold, detect_shadows

    def _create(self):
        return cv2.createBackgroundSubtractorKNN(self.history, self.dist2_threshold, self.detect_shadows)


class GSOCSubtractor(_OpenCVSubtractor):
    """opencv-contrib ``cv2.bgsegm.createBackgroundSubtractorGSOC`` (sample-based, no shadow class).

    Parameters
    ----------
    samples : samples kept per pixel (``nSamples``).
    replace_rate : probability of replacing a sample, how fast the model follows the scene.
    propagation_rate : probability of propagating a sample to a neighbour.
    learning_rate : model update rate in :meth:`apply` (0 = frozen; see :class:`_OpenCVSubtractor`).
    """

    def __init__(self, samples: int = 20, replace_rate: float = 0.003, propagation_rate: float = 0.01,
                 learning_rate: float = 1e-4, cleanup: MaskCleanup = MaskCleanup()):
        super().__init__(learning_rate, cleanup)
        if not hasattr(cv2, "bgsegm"):
            raise InputError("method", "gsoc needs OpenCV's contrib modules (install opencv-contrib-python-headless)")
        self.samples, self.replace_rate, self.propagation_rate = samples, replace_rate, propagation_rate

    def _create(self):
        return cv2.bgsegm.createBackgroundSubtractorGSOC(
            nSamples=self.samples, replaceRate=self.replace_rate, propagationRate=self.propagation_rate
        )
