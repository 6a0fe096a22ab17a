"""pipeline/vision/facing.py: the facing cue on drawn heads and on real frames."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.evaluation.real import ClipLabel, median_background
from pipeline.vision import video as video_io
from pipeline.vision.background import make_subtractor
from pipeline.vision.facing import Facing, FacingCue

SKIN = (120, 150, 200)  # BGR: a light skin tone (Cr ≈ 150, Cb ≈ 105)
HAIR = (30, 30, 35)
SHIRT = (120, 40, 20)


def _person(face_side: int | None) -> tuple[np.ndarray, np.ndarray]:
    """A 120-pixel-tall person before a white wall: head (the face on the ``face_side`` half:
    +1 image right, -1 left, None: hair all round), shirt, trousers. Returns (image, silhouette)."""
    image = np.full((200, 160, 3), 235, np.uint8)
    silhouette = np.zeros((200, 160), bool)
    top, cx = 40, 80
    silhouette[top:top + 20, cx - 8:cx + 8] = True
    image[top:top + 20, cx - 8:cx + 8] = HAIR
    if face_side is not None:
        x0, x1 = (cx, cx + 8) if face_side > 0 else (cx - 8, cx)
        image[top + 4:top + 18, x0:x1] = SKIN
    silhouette[top + 20:top + 120, cx - 20:cx + 20] = True
    image[top + 20:top + 70, cx - 20:cx + 20] = SHIRT
    image[top + 70:top + 120, cx - 20:cx + 20] = HAIR
    return image, silhouette


def test_the_skin_of_a_profile_shows_the_side_the_person_faces():
    cue = FacingCue()
    for side, facing in ((1, Facing.IMAGE_RIGHT), (-1, Facing.IMAGE_LEFT)):
        image, silhouette = _person(side)
        assert cue.skin_offset(image, silhouette) * side > 0.2
        assert cue(image, silhouette) == facing
    assert cue(*_person(None)) == Facing.UNKNOWN  # the back of the head: no skin, no answer
    assert cue(np.zeros((50, 50, 3), np.uint8), np.zeros((50, 50), bool)) == Facing.UNKNOWN
    small = _person(1)
    shrunk = [cv2.resize(a.astype(np.uint8), (40, 50), interpolation=cv2.INTER_NEAREST) for a in small]
    assert cue(shrunk[0], shrunk[1].astype(bool)) == Facing.UNKNOWN  # 30 px tall: too small to tell


def test_the_cue_reads_a_larger_frame_and_refuses_a_smaller_one():
    image, silhouette = _person(1)
    big = cv2.resize(image, None, fx=3, fy=3, interpolation=cv2.INTER_NEAREST)
    assert FacingCue()(big, silhouette) == Facing.IMAGE_RIGHT  # the frame at the video's size, the mask at the processing size
    with pytest.raises(InputError, match="silhouette"):
        FacingCue().head_region(image[:100], silhouette)


def test_real_people_facing_the_camera_or_a_side(shared_data):
    """BII Sneeze-Cough S001: a frontal face on most frames facing the camera, none from the side."""
    folder = shared_data / "video" / "biisc"
    background = median_background(sorted(folder.glob("S001_*_WLK_*.avi")))
    cue = FacingCue()
    shown = {}
    for name in ("S001_M_WAVE_STD_FCE", "S001_M_WAVE_STD_LFT", "S001_M_STRE_STD_RGT"):
        clip = folder / f"{name}.avi"
        info = video_io.probe(clip)
        size = video_io.processing_size(info.width, info.height, 320)
        subtractor = make_subtractor("horprasert").fit([cv2.resize(background, size, interpolation=cv2.INTER_AREA)] * 2)
        frames = list(video_io.read_frames(clip))  # the cue reads the video's own size
        shown[ClipLabel.parse(clip).facing] = [cue(f, subtractor.apply(video_io.at_size(f, size))) for f in frames]
    camera = np.mean([f == Facing.CAMERA for f in shown["FCE"]])
    assert camera >= 0.8, camera
    for side, right in (("LFT", Facing.IMAGE_RIGHT), ("RGT", Facing.IMAGE_LEFT)):
        assert not any(f == Facing.CAMERA for f in shown[side])
        spoken = [f for f in shown[side] if f != Facing.UNKNOWN]
        assert spoken and np.mean([f == right for f in spoken]) >= 0.7, (side, spoken)
