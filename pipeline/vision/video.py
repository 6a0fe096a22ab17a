"""Video and image-sequence I/O through OpenCV, with clear errors for bad files.

Frames are ``(H, W, 3)`` ``uint8`` arrays in OpenCV's **BGR** channel order, everywhere in
``pipeline.vision``.

- :func:`probe` reads a video's header: frame count, fps, size, duration.
- :func:`read_frames` decodes a video frame by frame (optionally resized, optionally only the
  first ``max_frames``) and checks, as it goes, that the file delivers the frames its header
  declares.
- :func:`read_image_sequence` reads a folder of numbered images (the Wallflower benchmark data).
- :class:`VideoWriter` writes ``.mp4`` (MPEG-4 Part 2, fourcc ``mp4v``) or ``.webm`` (VP8,
  fourcc ``VP80``), chosen by the file's extension.

Every problem with the input — a missing file, a file that is not a video, no frames, a
truncated file, an absurd frame size, a header that disagrees with what decodes — raises
:class:`pipeline.errors.InputError` naming the file.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputError

#: Largest accepted frame width or height, pixels (both configurable per call).
MAX_SIDE = 4096

#: Decoded and declared frame counts may differ by this fraction of the declared count (or by
#: :data:`COUNT_SLACK_FRAMES`, whichever is larger) before the file is called inconsistent:
#: container headers often hold an estimate (duration × fps) rather than an exact count.
COUNT_TOLERANCE = 0.05
COUNT_SLACK_FRAMES = 2

#: fourcc by file extension for :class:`VideoWriter`.
FOURCC_BY_EXTENSION = {".mp4": "mp4v", ".webm": "VP80"}

#: First bytes of the containers OpenCV's FFmpeg back end commonly reads (offset, signature, name).
_SIGNATURES = (
    (4, b"ftyp", "MP4/QuickTime"),
    (0, b"\x1a\x45\xdf\xa3", "Matroska/WebM"),
    (0, b"RIFF", "AVI"),
    (0, b"OggS", "Ogg"),
    (0, b"FLV", "FLV"),
    (0, b"\x00\x00\x01\xba", "MPEG program stream"),
)

PathLikeStr = str | PathLike[str]


@dataclass(frozen=True)
class VideoInfo:
    """What a video's header declares.

    Attributes
    ----------
    frames : declared frame count (from the container; may be an estimate).
    fps : frames per second.
    width, height : frame size in pixels.
    duration_s : ``frames / fps``, seconds.
    """

    frames: int
    fps: float
    width: int
    height: int
    duration_s: float


def container_name(path: PathLikeStr) -> str | None:
    """The container format the file's first bytes announce, or None if none is recognised."""
    with open(path, "rb") as f:
        head = f.read(16)
    for offset, signature, name in _SIGNATURES:
        if head[offset : offset + len(signature)] == signature:
            return name
    return None


def _open(path: PathLikeStr) -> tuple[Path, cv2.VideoCapture]:
    """Open ``path`` with OpenCV, or raise InputError saying why it cannot be read."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "no such file")
    if not path.is_file():
        raise InputError(path, "is not a file (expected a video file such as .mp4, .webm, .mkv)")
    if path.stat().st_size == 0:
        raise InputError(path, "is empty (0 bytes), expected a video file")
    capture = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not capture.isOpened():
        capture.release()
        container = container_name(path)
        if container is None:
            raise InputError(path, "is not a video file OpenCV can read (no known container signature in its first bytes)")
        raise InputError(
            path,
            f"looks like a {container} file but OpenCV cannot open it: it is truncated, corrupt "
            "or holds no frames (e.g. a recording that was never finished)",
        )
    return path, capture


def _info(path: Path, capture: cv2.VideoCapture, max_side: int) -> VideoInfo:
    width = int(capture.get(cv2.CAP_PROP_FRAME_WIDTH))
    height = int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))
    fps = float(capture.get(cv2.CAP_PROP_FPS))
    frames = int(round(capture.get(cv2.CAP_PROP_FRAME_COUNT)))
    if width <= 0 or height <= 0:
        raise InputError(path, f"declares a frame size of {width}x{height}, expected positive width and height")
    if width > max_side or height > max_side:
        raise InputError(path, f"frame size {width}x{height} exceeds the limit of {max_side} pixels a side")
    if frames <= 0:
        raise InputError(path, f"declares {frames} frames, expected at least one")
    if not np.isfinite(fps) or fps <= 0 or fps > 1000:
        raise InputError(path, f"declares {fps} frames per second, expected a rate between 0 and 1000")
    return VideoInfo(frames=frames, fps=fps, width=width, height=height, duration_s=frames / fps)


def probe(path: PathLikeStr, max_side: int = MAX_SIDE) -> VideoInfo:
    """Read a video's header (no decoding beyond what OpenCV needs to open it).

    Parameters
    ----------
    path : the video file.
    max_side : largest accepted width or height, pixels.

    Raises
    ------
    InputError : missing file, not a video, unreadable/truncated container, no frames,
        frame size over ``max_side``, nonsensical fps.
    """
    path, capture = _open(path)
    try:
        return _info(path, capture, max_side)
    finally:
        capture.release()


def _counts_disagree(decoded: int, declared: int) -> bool:
    return abs(decoded - declared) > max(COUNT_SLACK_FRAMES, COUNT_TOLERANCE * declared)


def _check_size(size: tuple[int, int] | None, max_side: int) -> None:
    if size is None:
        return
    if len(size) != 2 or not all(isinstance(v, (int, np.integer)) and 0 < v <= max_side for v in size):
        raise InputError("size", f"expected (width, height) in pixels, each between 1 and {max_side}, got {size!r}")


def read_frames(
    path: PathLikeStr,
    max_frames: int | None = None,
    size: tuple[int, int] | None = None,
    *,
    max_side: int = MAX_SIDE,
    strict: bool = True,
) -> Iterator[np.ndarray]:
    """Decode a video frame by frame.

    The file is opened and its header checked at once (so a missing or broken file raises
    here, not at the first ``next``); frames are then decoded lazily.

    Parameters
    ----------
    path : the video file.
    max_frames : stop after this many frames (None: the whole file).
    size : ``(width, height)`` to resize every frame to (``cv2.INTER_AREA``); None keeps the
        file's size.
    max_side : largest accepted width or height of the file's frames, pixels.
    strict : when decoding ends with a frame count that disagrees with the header by more
        than :data:`COUNT_TOLERANCE` (a truncated or corrupt file), raise InputError after
        the last good frame; with ``strict=False`` only warn (``RuntimeWarning``). A file
        from which no frame at all decodes always raises.

    Yields
    ------
    frame : ``(H, W, 3)`` ``uint8`` BGR.
    """
    if max_frames is not None and max_frames < 0:
        raise InputError("max_frames", f"expected a non-negative frame count, got {max_frames}")
    _check_size(size, max_side)
    path, capture = _open(path)
    try:
        info = _info(path, capture, max_side)
    except InputError:
        capture.release()
        raise
    return _decode(path, capture, info, max_frames, size, strict)


def _decode(
    path: Path,
    capture: cv2.VideoCapture,
    info: VideoInfo,
    max_frames: int | None,
    size: tuple[int, int] | None,
    strict: bool,
) -> Iterator[np.ndarray]:
    decoded = 0
    try:
        while max_frames is None or decoded < max_frames:
            ok, frame = capture.read()
            if not ok:
                break
            if frame.ndim == 2:
                frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
            if frame.shape[1] != info.width or frame.shape[0] != info.height:
                raise InputError(
                    path,
                    f"frame {decoded} decodes as {frame.shape[1]}x{frame.shape[0]}, "
                    f"but the header declares {info.width}x{info.height}",
                )
            if size is not None:
                frame = at_size(frame, size)
            decoded += 1
            yield frame
    finally:
        capture.release()
    if decoded == 0 and max_frames != 0:
        raise InputError(path, f"no frame could be decoded (the header declares {info.frames}): the file is corrupt or truncated")
    reached_end = max_frames is None or decoded < max_frames
    if reached_end and _counts_disagree(decoded, info.frames):
        problem = (
            f"decoding stopped after {decoded} frames but the header declares {info.frames}: "
            "the file is truncated or corrupt"
            if decoded < info.frames
            else f"{decoded} frames decoded but the header declares only {info.frames}: the header is wrong"
        )
        if strict:
            raise InputError(path, problem)
        warnings.warn(f"{path}: {problem}", RuntimeWarning, stacklevel=2)


def count_frames(path: PathLikeStr, max_side: int = MAX_SIDE) -> int:
    """Frames that actually decode (grabs each one; slower than :func:`probe`, exact).

    Raises InputError if the file cannot be opened or no frame decodes.
    """
    path, capture = _open(path)
    try:
        _info(path, capture, max_side)
        count = 0
        while capture.grab():
            count += 1
    finally:
        capture.release()
    if count == 0:
        raise InputError(path, "no frame could be decoded: the file is corrupt or truncated")
    return count


def _natural_key(path: Path) -> list:
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def image_sequence_paths(folder: PathLikeStr, pattern: str = "*.png") -> list[Path]:
    """The images in ``folder`` matching ``pattern``, in natural (numeric) order.

    Raises InputError if the folder is missing or holds no matching file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "no such folder (expected a folder of numbered image frames)")
    paths = sorted((p for p in folder.glob(pattern) if p.is_file()), key=_natural_key)
    if not paths:
        raise InputError(folder, f"holds no files matching {pattern!r}")
    return paths


def read_image_sequence(
    folder: PathLikeStr,
    pattern: str = "*.png",
    max_frames: int | None = None,
    size: tuple[int, int] | None = None,
    *,
    max_side: int = MAX_SIDE,
) -> Iterator[np.ndarray]:
    """Read a folder of numbered images (``b00000.png``, ``b00001.png``, ...) as frames.

    Files are taken in natural order (``frame2`` before ``frame10``). Every image must have
    the size of the first.

    Parameters
    ----------
    folder : the folder.
    pattern : glob pattern of the frame files.
    max_frames, size, max_side : as for :func:`read_frames`.

    Yields
    ------
    frame : ``(H, W, 3)`` ``uint8`` BGR (grey images are expanded to three channels).
    """
    _check_size(size, max_side)
    paths = image_sequence_paths(folder, pattern)
    if max_frames is not None:
        paths = paths[:max_frames]
    return _read_images(paths, size, max_side)


def _read_images(paths: list[Path], size: tuple[int, int] | None, max_side: int) -> Iterator[np.ndarray]:
    first_shape = None
    for path in paths:
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if frame is None:
            raise InputError(path, "is not an image OpenCV can read")
        if first_shape is None:
            if frame.shape[0] > max_side or frame.shape[1] > max_side:
                raise InputError(path, f"image size {frame.shape[1]}x{frame.shape[0]} exceeds the limit of {max_side} pixels a side")
            first_shape = frame.shape
        elif frame.shape != first_shape:
            raise InputError(
                path,
                f"image is {frame.shape[1]}x{frame.shape[0]} but the sequence's first image is "
                f"{first_shape[1]}x{first_shape[0]}",
            )
        if size is not None and (frame.shape[1], frame.shape[0]) != tuple(size):
            frame = cv2.resize(frame, tuple(size), interpolation=cv2.INTER_AREA)
        yield frame


class VideoWriter:
    """Write frames to ``.mp4`` (fourcc ``mp4v``) or ``.webm`` (VP8, ``VP80``) by extension.

    Use as a context manager::

        with VideoWriter("out.mp4", fps=25, size=(320, 240)) as video:
            for frame in frames:
                video.write(frame)

    Parameters
    ----------
    path : output file; its extension picks the codec (see :data:`FOURCC_BY_EXTENSION`).
    fps : frames per second, > 0.
    size : ``(width, height)`` in pixels; every frame written must have this size.

    Attributes
    ----------
    frames_written : how many frames have been written.

    Raises
    ------
    InputError : unknown extension, missing output folder, bad fps/size, or OpenCV cannot
        open the codec.
    """

    def __init__(self, path: PathLikeStr, fps: float, size: tuple[int, int]):
        self.path = Path(path)
        extension = self.path.suffix.lower()
        if extension not in FOURCC_BY_EXTENSION:
            raise InputError(self.path, f"unsupported video extension {extension!r}, expected one of {sorted(FOURCC_BY_EXTENSION)}")
        if not self.path.parent.is_dir():
            raise InputError(self.path, f"the output folder {self.path.parent} does not exist")
        if not (np.isfinite(fps) and 0 < fps <= 1000):
            raise InputError("fps", f"expected a frame rate between 0 and 1000, got {fps!r}")
        _check_size(size, MAX_SIDE)
        self.fps = float(fps)
        self.size = (int(size[0]), int(size[1]))
        self.fourcc = FOURCC_BY_EXTENSION[extension]
        self.frames_written = 0
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*self.fourcc), self.fps, self.size)
        if not self._writer.isOpened():
            self._writer.release()
            raise InputError(self.path, f"OpenCV cannot open a {self.fourcc} encoder for {extension} files in this build")

    def write(self, frame: np.ndarray) -> None:
        """Append one frame: ``(H, W, 3)`` ``uint8`` BGR, or ``(H, W)`` ``uint8``/``bool`` (grey; True → 255)."""
        if self._writer is None:
            raise InputError(self.path, "the writer is closed")
        frame = np.asarray(frame)
        if frame.dtype == bool:
            frame = frame.astype(np.uint8) * 255
        if frame.dtype != np.uint8:
            raise InputError("frame", f"expected dtype uint8 or bool, got {frame.dtype}")
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        width, height = self.size
        if frame.shape != (height, width, 3):
            raise InputError("frame", f"expected shape ({height}, {width}, 3) or ({height}, {width}), got {frame.shape}")
        self._writer.write(np.ascontiguousarray(frame))
        self.frames_written += 1

    def close(self) -> None:
        """Finish the file (idempotent)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def at_size(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``frame`` resized to ``size`` ``(width, height)`` as :func:`read_frames` resizes (``INTER_AREA``;
    the frame itself when it has that size already)."""
    if (frame.shape[1], frame.shape[0]) == tuple(size):
        return frame
    return cv2.resize(frame, tuple(size), interpolation=cv2.INTER_AREA)


def processing_size(width: int, height: int, process_width: int) -> tuple[int, int]:
    """The processing size for a ``width`` × ``height`` video: ``process_width`` wide (never
    upscaled), aspect kept, both sides even (video encoders need it)."""
    target = min(int(process_width), width)
    h = int(round(height * target / width))
    return target - target % 2, max(2, h - h % 2)
