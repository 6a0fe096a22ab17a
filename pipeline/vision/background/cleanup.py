"""Mask clean-up: the same morphology for every method's raw foreground.

:class:`MaskCleanup` opens, closes, removes small blobs and fills holes, in that order, each
step off at 0; :data:`NO_CLEANUP` leaves the raw mask as it is. Every
:class:`~.base.BackgroundSubtractor` applies its clean-up in
:meth:`~.base.BackgroundSubtractor.apply`, so that all methods compare on the same footing.

Masks are ``(H, W)`` bool, True = foreground; sizes are pixels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from ...errors import InputError


def largest_blob(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected blob of ``mask`` ``(H, W)`` bool (the person, in a one-person
    scene), as bool; all False when the mask is empty."""
    count, labels, stats, _ = cv2.connectedComponentsWithStats(np.asarray(mask, np.uint8), connectivity=8)
    if count < 2:
        return np.zeros(np.shape(mask), bool)
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def _disk(radius: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


@dataclass(frozen=True)
class MaskCleanup:
    """Morphological clean-up of a raw foreground mask, in this order:

    1. opening with a disk of ``open_radius`` pixels (removes speckle; 0 = off),
    2. closing with a disk of ``close_radius`` pixels (joins nearby pieces; 0 = off),
    3. removal of 8-connected blobs smaller than ``min_blob_area`` pixels (0 = off),
    4. filling of holes (background regions not connected to the image border) of at most
       ``max_hole_area`` pixels (None = every hole, 0 = off).

    The defaults are what measured best on ``vfriend eval background`` (docs/background.md):
    opening and closing cost more at the body's concave edges (between the legs, under the
    arms) than they gained; blob removal and hole filling pay on both sequences.
    """

    open_radius: int = 0
    close_radius: int = 0
    min_blob_area: int = 20
    max_hole_area: int | None = None

    def __post_init__(self):
        for name in ("open_radius", "close_radius", "min_blob_area"):
            if getattr(self, name) < 0:
                raise InputError(name, f"expected a non-negative number of pixels, got {getattr(self, name)}")
        if self.max_hole_area is not None and self.max_hole_area < 0:
            raise InputError("max_hole_area", f"expected a non-negative number of pixels or None, got {self.max_hole_area}")

    def __call__(self, mask: np.ndarray, background_holes: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
                 ) -> np.ndarray:
        """``(H, W)`` bool → cleaned ``(H, W)`` bool.

        ``background_holes``, if given, judges the holes step 4 would fill: called with the
        ``(H, W)`` int32 hole labels (0 = not a hole, 1…n) and their ``(n,)`` pixel counts, it
        returns ``(n,)`` bool, True for a hole that is background after all and stays open.
        """
        image = mask.astype(np.uint8)
        if self.open_radius:
            image = cv2.morphologyEx(image, cv2.MORPH_OPEN, _disk(self.open_radius))
        if self.close_radius:
            # Pad so that closing does not glue the mask to the image border.
            r = self.close_radius
            padded = cv2.copyMakeBorder(image, r, r, r, r, cv2.BORDER_CONSTANT, value=0)
            image = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, _disk(r))[r:-r, r:-r]
        if self.min_blob_area:
            image = self._remove_small_blobs(image)
        if self.max_hole_area != 0:
            image = self._fill_holes(image, background_holes)
        return image.astype(bool)

    def _remove_small_blobs(self, image: np.ndarray) -> np.ndarray:
        _, labels, stats, _ = cv2.connectedComponentsWithStats(image, connectivity=8)
        keep = (stats[:, cv2.CC_STAT_AREA] >= self.min_blob_area).astype(np.uint8)
        keep[0] = 0
        if keep[1:].all():
            return image
        return np.take(keep, labels)

    def _fill_holes(self, image: np.ndarray, background_holes=None) -> np.ndarray:
        # Flood the background from a one-pixel frame around the image: what stays unflooded
        # is enclosed by the foreground (4-connected background, 8-connected foreground).
        flooded = cv2.copyMakeBorder(image, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
        cv2.floodFill(flooded, None, (0, 0), 1)
        holes = (flooded[1:-1, 1:-1] == 0).astype(np.uint8)
        if (self.max_hole_area is not None or background_holes is not None) and holes.any():
            _, labels, stats, _ = cv2.connectedComponentsWithStats(holes, connectivity=4)
            area = stats[:, cv2.CC_STAT_AREA]
            fill = np.ones(len(area), bool)
            fill[0] = False
            if self.max_hole_area is not None:
                fill &= area <= self.max_hole_area
            if background_holes is not None:
                # A hole smaller than the smallest blob kept is below the mask's resolution
                # either way: filled, whatever the judge says.
                stays_open = np.asarray(background_holes(labels, area[1:]), bool) & (area[1:] >= self.min_blob_area)
                fill[1:] &= ~stays_open
            holes = np.take(fill.astype(np.uint8), labels)
        return image | holes


NO_CLEANUP = MaskCleanup(open_radius=0, close_radius=0, min_blob_area=0, max_hole_area=0)
