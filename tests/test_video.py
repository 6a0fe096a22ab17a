"""Video I/O: round trips through both codecs, and a clear InputError for each kind of bad file."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.vision.video import VideoInfo, VideoWriter, count_frames, probe, read_frames, read_image_sequence

WIDTH, HEIGHT, FPS = 64, 48, 10


def _frames(n: int, seed: int = 0) -> list[np.ndarray]:
    """Smooth moving gradients (compress well, so decoding error stays small)."""
    y, x = np.mgrid[:HEIGHT, :WIDTH]
    return [
        np.stack([(x * 4 + 7 * t) % 256, (y * 5 + 3 * t) % 256, np.full_like(x, (seed * 50 + 20 * t) % 256)], -1).astype(np.uint8)
        for t in range(n)
    ]


def _write(path, n: int) -> list[np.ndarray]:
    frames = _frames(n)
    with VideoWriter(path, FPS, (WIDTH, HEIGHT)) as video:
        for frame in frames:
            video.write(frame)
    assert video.frames_written == n
    return frames


@pytest.mark.parametrize("extension", [".mp4", ".webm"])
def test_round_trip(tmp_path, extension):
    path = tmp_path / f"clip{extension}"
    written = _write(path, 12)
    assert probe(path) == VideoInfo(frames=12, fps=FPS, width=WIDTH, height=HEIGHT, duration_s=12 / FPS)
    decoded = list(read_frames(path))
    assert len(decoded) == 12 and count_frames(path) == 12
    assert all(f.shape == (HEIGHT, WIDTH, 3) and f.dtype == np.uint8 for f in decoded)
    error = np.mean([np.abs(a.astype(int) - b).mean() for a, b in zip(decoded, written)])
    assert error < 12, f"decoded frames differ from the written ones by {error:.1f} grey levels on average"


def test_read_frames_max_frames_and_resize(tmp_path):
    path = tmp_path / "clip.mp4"
    _write(path, 10)
    frames = list(read_frames(path, max_frames=4, size=(32, 24)))
    assert len(frames) == 4 and frames[0].shape == (24, 32, 3)


def test_writer_accepts_masks_and_rejects_wrong_shapes(tmp_path):
    with VideoWriter(tmp_path / "mask.mp4", FPS, (WIDTH, HEIGHT)) as video:
        video.write(np.zeros((HEIGHT, WIDTH), bool))
        with pytest.raises(InputError, match="expected shape"):
            video.write(np.zeros((HEIGHT + 1, WIDTH, 3), np.uint8))
        with pytest.raises(InputError, match="dtype"):
            video.write(np.zeros((HEIGHT, WIDTH, 3), np.float32))
    assert count_frames(tmp_path / "mask.mp4") == 1


def test_writer_rejects_unknown_extension_and_missing_folder(tmp_path):
    with pytest.raises(InputError, match="unsupported video extension"):
        VideoWriter(tmp_path / "clip.xyz", FPS, (WIDTH, HEIGHT))
    with pytest.raises(InputError, match="does not exist"):
        VideoWriter(tmp_path / "nope" / "clip.mp4", FPS, (WIDTH, HEIGHT))


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file") as error:
        probe(tmp_path / "absent.mp4")
    assert error.value.source.endswith("absent.mp4")
    with pytest.raises(InputError, match="no such file"):
        read_frames(tmp_path / "absent.mp4")


def test_text_file_renamed_mp4(tmp_path):
    path = tmp_path / "notes.mp4"
    path.write_text("this is not a video\n" * 50)
    with pytest.raises(InputError, match="not a video"):
        probe(path)
    with pytest.raises(InputError, match="not a video"):
        read_frames(path)


def test_empty_file(tmp_path):
    path = tmp_path / "empty.mp4"
    path.write_bytes(b"")
    with pytest.raises(InputError, match="empty"):
        probe(path)


def test_zero_frame_video(tmp_path):
    path = tmp_path / "zero.mp4"
    with VideoWriter(path, FPS, (WIDTH, HEIGHT)):
        pass
    with pytest.raises(InputError, match="truncated, corrupt or holds no frames"):
        probe(path)


def test_truncated_mp4(tmp_path):
    # OpenCV's MP4 writer puts the index (moov atom) at the end, so half a file cannot be opened.
    path = tmp_path / "clip.mp4"
    _write(path, 40)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="MP4.*truncated"):
        list(read_frames(path))


def test_truncated_webm_reports_frames_read_vs_declared(tmp_path):
    # A WebM file cut in half still opens and declares its full length; decoding stops early.
    path = tmp_path / "clip.webm"
    _write(path, 40)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    assert probe(path).frames == 40
    frames = []
    with pytest.raises(InputError, match=r"stopped after \d+ frames but the header declares 40"):
        for frame in read_frames(path):
            frames.append(frame)
    assert 0 < len(frames) < 40
    with pytest.warns(RuntimeWarning, match="truncated"):
        assert len(list(read_frames(path, strict=False))) == len(frames)
    # Stopping before the damage is no error.
    assert len(list(read_frames(path, max_frames=len(frames)))) == len(frames)


def test_webm_cut_after_header_decodes_nothing(tmp_path):
    path = tmp_path / "clip.webm"
    _write(path, 40)
    data = path.read_bytes()
    for cut in range(200, len(data) // 2, 50):  # the first cut that still opens
        path.write_bytes(data[:cut])
        capture = cv2.VideoCapture(str(path))
        opened, first = capture.isOpened(), capture.read()[0]
        capture.release()
        if opened and not first:
            break
    else:
        pytest.skip("no cut point gives a WebM that opens but decodes no frame in this OpenCV build")
    with pytest.raises(InputError, match="no frame could be decoded"):
        list(read_frames(path, strict=False))


def test_absurd_size_limit(tmp_path):
    path = tmp_path / "clip.mp4"
    _write(path, 3)
    with pytest.raises(InputError, match="exceeds the limit of 32 pixels"):
        probe(path, max_side=32)
    with pytest.raises(InputError, match="size"):
        read_frames(path, size=(0, 10))


def test_image_sequence(tmp_path):
    for i, frame in enumerate(_frames(11)):
        cv2.imwrite(str(tmp_path / f"f{i}.png"), frame)
    frames = list(read_image_sequence(tmp_path))
    assert len(frames) == 11
    np.testing.assert_array_equal(frames[10], _frames(11)[10])  # natural order: f10 after f9, PNG lossless
    cv2.imwrite(str(tmp_path / "f11.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(InputError, match="f11.png: image is 10x10"):
        list(read_image_sequence(tmp_path))
    with pytest.raises(InputError, match="no files matching"):
        read_image_sequence(tmp_path, pattern="*.bmp")
    with pytest.raises(InputError, match="no such folder"):
        read_image_sequence(tmp_path / "absent")


def test_real_videos_probe(shared_data):
    video = shared_data / "video"
    info = probe(video / "one-by-one-person-detection.mp4")
    assert (info.width, info.height, info.fps, info.frames) == (768, 432, 10.0, 1394)
    walk = probe(video / "walk.mkv")
    assert (walk.width, walk.height) == (640, 480)
    assert count_frames(video / "walk.mkv") == 89
    first = next(read_frames(video / "one-by-one-person-detection.mp4", max_frames=1))
    assert first.shape == (432, 768, 3)


def test_wallflower_sequence(shared_data):
    frames = list(read_image_sequence(shared_data / "video" / "wallflower-camouflage" / "input", max_frames=5))
    assert len(frames) == 5 and frames[0].shape == (120, 160, 3)
