"""Which way the person faces, from the pixels: a frontal face in the head region means they face
the camera; a face seen from the side shows its skin on the side it faces.

A silhouette hardly tells front from back, or a person facing left from one facing right; the
frame does. :class:`FacingCue` answers a :class:`Facing` for each frame.

**Toward the camera.** :class:`FacingCue` cuts the head
region from the top of the person's silhouette (the top :data:`HEAD_BAND` of its height,
:data:`HEAD_WIDTH` of it wide, around the head's median column), upscales it so that the face
is large enough for OpenCV's frontal-face Haar cascade (Viola & Jones 2001, shipped with
OpenCV as ``haarcascade_frontalface_alt2.xml``), and runs the cascade there, on the frame at
the video's own resolution (the processing size loses the face) and without equalising the
crop's histogram (the bright wall around a dark face would wash it out). On the BII
Sneeze-Cough clips (people 70–130 px tall at 480 × 290) it fires on 64–96 % of the frames of a
person facing the camera and on 0–6 % of frames of a person seen from the side; the profile
cascade was tried for the side and left out (it fires on frontal faces about as often as on
profiles, and on 0–40 % of profiles).

**To one side.** With no frontal face, the skin-coloured pixels of the top :data:`SKIN_BAND`
of the silhouette (the classic YCrCb rule, Chai & Ngan 1999) lie off the head's centre toward
the side the person faces (face forward, hair behind): an offset of more than
:data:`SIDE_OFFSET` of the head's width says image right or image left. On the same clips
that is the right side on about 90 % of the frames where it speaks, which is 40–90 % of the
frames of people seen from the side (a hand beside the face, or a head too small to show
skin, leaves it silent).

The cue only ever says where the person faces when the pixels show it; otherwise
:attr:`Facing.UNKNOWN` (a back view, a head too small, a missed detection), so it never pushes
the tracker anywhere on no evidence.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import cv2
import numpy as np

from ..errors import InputError
from .background import largest_blob

#: The head region: this fraction of the silhouette's height from its top row (crown to chin
#: and a little more) ...
HEAD_BAND = 0.27
#: ... this fraction of the height wide, centred on the head's median column, with this much
#: of the height added above the top row (hair and a raised hand cut the top).
HEAD_WIDTH = 0.32
HEAD_ABOVE = 0.05
#: The crop is resized to this many pixels tall: four times the head region of a person
#: 130 pixels tall ...
CROP_HEIGHT = 160
#: ... where a face is at least this many pixels (a quarter of the crop): the cascade searches
#: no smaller scales, which halves its time (8 → 5 ms a frame) and finds as many faces.
FACE_MIN_PIXELS = 40
#: Silhouettes shorter than this (pixels of the silhouette) are too small to show a face.
MIN_PERSON_HEIGHT = 40
CASCADE = "haarcascade_frontalface_alt2.xml"
#: The side cue looks at the top of the silhouette, this fraction of its height (the head) ...
SKIN_BAND = 0.13
#: ... and speaks when the skin's mean column lies this fraction of the head's width off its centre,
SIDE_OFFSET = 0.08
#: with at least this many skin pixels (of the silhouette's size).
MIN_SKIN_PIXELS = 3
#: Skin in YCrCb: Cr and Cb within these ranges (inclusive).
SKIN_CR, SKIN_CB = (135, 180), (80, 130)


class Facing(IntEnum):
    """Where a frame shows the person facing: the camera, image right or left, or not known."""

    UNKNOWN = 0
    CAMERA = 1
    IMAGE_RIGHT = 2
    IMAGE_LEFT = 3


@dataclass(frozen=True)
class _Person:
    """The person's blob in the silhouette: ``mask`` ``(h, w)`` bool, its ``top`` row and
    ``height`` (pixels of the silhouette), and the image's scale over the silhouette's."""

    mask: np.ndarray
    top: int
    height: int
    sx: float
    sy: float


class FacingCue:
    """``cue(image, silhouette) -> Facing``: where the pixels show the person facing.

    ``silhouette``: ``(h, w)`` bool foreground at the processing size; ``image``: ``(H, W, 3)``
    uint8 BGR, the same frame at that size or larger — best the video's own size: a face is
    found on 64–96 % of the frames of the BII Sneeze-Cough people facing the camera at their
    480 × 290, on 0–50 % at 320 × 194. Costs a few milliseconds a frame.
    """

    def __init__(self, cascade: str = CASCADE, min_neighbors: int = 3):
        path = cv2.data.haarcascades + cascade
        self.detector = cv2.CascadeClassifier(path)
        if self.detector.empty():
            raise InputError(path, "is not an OpenCV cascade file")
        self.min_neighbors = int(min_neighbors)

    @staticmethod
    def _person(image: np.ndarray, silhouette: np.ndarray) -> _Person | None:
        """The silhouette's largest blob, when it is big enough to show a face; None otherwise."""
        h, w = silhouette.shape
        if image.ndim != 3 or image.shape[0] < h or image.shape[1] < w:
            raise InputError("silhouette", f"expected at most the image's size {image.shape[:2]}, got {silhouette.shape}")
        mask = largest_blob(silhouette)
        rows = np.flatnonzero(mask.any(axis=1))
        if len(rows) == 0 or rows[-1] - rows[0] + 1 < MIN_PERSON_HEIGHT:
            return None
        return _Person(mask, int(rows[0]), int(rows[-1] - rows[0] + 1), image.shape[1] / w, image.shape[0] / h)

    def head_region(self, image: np.ndarray, silhouette: np.ndarray) -> np.ndarray | None:
        """The grey head crop, :data:`CROP_HEIGHT` pixels tall, uint8, or None when the
        silhouette is empty or too small."""
        person = self._person(image, silhouette)
        return None if person is None else self._head_crop(image, person)

    def sees_face(self, image: np.ndarray, silhouette: np.ndarray) -> bool:
        """Whether a frontal face shows in the person's head region."""
        person = self._person(image, silhouette)
        return person is not None and self._face_in(image, person)

    @classmethod
    def skin_offset(cls, image: np.ndarray, silhouette: np.ndarray) -> float | None:
        """How far the head's skin lies right (+) or left (−) of the head's centre, in head
        widths; None when the head shows fewer than :data:`MIN_SKIN_PIXELS` skin pixels."""
        person = cls._person(image, silhouette)
        return None if person is None else cls._skin_offset(image, person)

    def __call__(self, image: np.ndarray, silhouette: np.ndarray) -> Facing:
        person = self._person(image, silhouette)
        if person is None:
            return Facing.UNKNOWN
        if self._face_in(image, person):
            return Facing.CAMERA
        offset = self._skin_offset(image, person)
        if offset is None or abs(offset) <= SIDE_OFFSET:
            return Facing.UNKNOWN
        return Facing.IMAGE_RIGHT if offset > 0 else Facing.IMAGE_LEFT

    @staticmethod
    def _head_crop(image: np.ndarray, person: _Person) -> np.ndarray | None:
        band = person.mask[person.top:int(person.top + HEAD_BAND * person.height) + 1]
        centre = float(np.median(np.nonzero(band)[1]))
        half = 0.5 * HEAD_WIDTH * person.height
        top, height, sx, sy = person.top, person.height, person.sx, person.sy
        y0, y1 = max(0, int((top - HEAD_ABOVE * height) * sy)), int((top + HEAD_BAND * height + 1) * sy)
        x0, x1 = max(0, int((centre - half) * sx)), int((centre + half + 1) * sx)
        crop = image[y0:y1, x0:x1]
        if crop.size == 0:
            return None
        scale = CROP_HEIGHT / crop.shape[0]
        grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
        return cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)

    def _face_in(self, image: np.ndarray, person: _Person) -> bool:
        crop = self._head_crop(image, person)
        if crop is None:
            return False
        faces = self.detector.detectMultiScale(crop, scaleFactor=1.1, minNeighbors=self.min_neighbors,
                                               minSize=(FACE_MIN_PIXELS, FACE_MIN_PIXELS))
        return len(faces) > 0

    @staticmethod
    def _skin_offset(image: np.ndarray, person: _Person) -> float | None:
        top, end = person.top, int(person.top + SKIN_BAND * person.height)
        head = person.mask[top:end]
        xs = np.nonzero(head)[1]
        if len(xs) == 0:
            return None
        band = cv2.resize(image[int(top * person.sy):int(end * person.sy)], (head.shape[1], head.shape[0]),
                          interpolation=cv2.INTER_AREA)
        ycc = cv2.cvtColor(band, cv2.COLOR_BGR2YCrCb)
        skin = (head & (ycc[..., 1] >= SKIN_CR[0]) & (ycc[..., 1] <= SKIN_CR[1])
                & (ycc[..., 2] >= SKIN_CB[0]) & (ycc[..., 2] <= SKIN_CB[1]))
        skin_x = np.nonzero(skin)[1]
        if len(skin_x) < MIN_SKIN_PIXELS:
            return None
        return float((skin_x.mean() - xs.mean()) / (xs.max() - xs.min() + 1))
