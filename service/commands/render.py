"""``vfriend render-actor``: render a person moving by a motion into a video with its ground truth.

Writes into ``--out``:

- ``video.mp4``: the rendered frames (room, soft shadow, shaded body, lighting drift, noise);
- ``masks/000000.png`` …: the true foreground mask of each frame, 0/255 (the person, no shadow);
- ``truth.npz``: ``poses`` (T, 14, 3) metres as rendered, ``joints``, ``fps``, ``offset`` (3,) —
  the shift added to the source motion to centre it (``poses = source + offset``) —, ``stature``,
  ``person``, ``take`` and ``source``; loads with ``allow_pickle=False``;
- ``camera.json``: the camera (:meth:`Camera.save`), consistent with ``poses``;
- ``background.png``: the clean background.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from pipeline import skeleton
from pipeline.errors import InputError
from pipeline.evaluation.tracking import choose_motion
from pipeline.motion import Motion
from pipeline.vision import render
from pipeline.vision.camera import Camera
from pipeline.vision.scene import procedural_room
from pipeline.vision.video import VideoWriter


def _choose_motion(paths: list[str], take: int, person: str) -> Motion:
    """The motion of ``person`` (A or B) in take ``take`` of the data at ``paths``
    (:func:`pipeline.evaluation.tracking.choose_motion`, shared with ``vfriend eval tracking``)."""
    return choose_motion(paths, person=person, take=take)[0]


def _background(path: str | None, camera: Camera, seed: int) -> np.ndarray:
    if path is None:
        return procedural_room(camera, seed=seed)
    if not Path(path).is_file():
        raise InputError(path, "no such background image file")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(path, "is not an image OpenCV can read (expected PNG, JPEG, BMP, ...)")
    size = (camera.width, camera.height)
    if image.shape[1::-1] != size:
        shrinking = image.shape[1] > camera.width
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)
    return image


def render_actor(args) -> int:
    width, height = args.size
    if width % 2 or height % 2:
        # MPEG-4 encoders drop an odd last row/column, so the video would not match the masks.
        raise InputError("--size", f"width and height must be even for MPEG-4 video, got {width}x{height}")
    motion = _choose_motion(args.motion, args.take, args.person)
    positions, offset = render.centre_on_floor(motion.positions)
    camera = Camera.default(width, height)
    background = _background(args.background, camera, args.seed)

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError(out, "exists and is not a folder")
    masks_dir = out / "masks"
    masks_dir.mkdir(parents=True, exist_ok=True)
    stature = skeleton.height(positions)

    with VideoWriter(out / "video.mp4", motion.fps, (width, height)) as video:
        frames = render.render_frames(positions, camera, background, seed=args.seed, fps=motion.fps, stature=stature)
        for i, (frame, mask) in enumerate(frames):
            video.write(frame)
            cv2.imwrite(str(masks_dir / f"{i:06d}.png"), mask.astype(np.uint8) * 255)

    np.savez_compressed(
        out / "truth.npz", poses=positions, joints=np.array(skeleton.JOINTS), fps=np.float64(motion.fps),
        offset=offset, stature=np.float64(stature), person=np.array(args.person), take=np.int64(args.take),
        source=np.array(" ".join(args.motion)),
    )
    camera.save(out / "camera.json")
    cv2.imwrite(str(out / "background.png"), background)
    print(json.dumps({"out": str(out), "frames": int(len(positions)), "fps": float(motion.fps),
                      "size": [width, height], "person": args.person, "take": args.take,
                      "offset": [round(float(v), 6) for v in offset], "stature": round(stature, 4)}))
    return 0
