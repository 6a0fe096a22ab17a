"""Two-person text reader (hhi-butepage): joints, units, world frame, resampling, annotation crop.

The real-data tests need ../shared/data/hhi-butepage.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.body_frame import heading, root_position
from pipeline.errors import InputError
from pipeline.mocap import hhi

ACTIONS = ("parachute", "rocket", "shaking", "waving")


@pytest.fixture(scope="module")
def root(shared_data):
    return shared_data / "hhi-butepage"


@pytest.fixture(scope="module")
def cropped(root):
    return hhi.load_hhi(root)


@pytest.fixture(scope="module")
def whole(root):
    return {take.name: take for take in hhi.load_hhi(root, crop=False)}


@pytest.mark.needs_shared_data
def test_all_32_recordings_load_with_both_users_of_equal_length(cropped):
    assert len(cropped) == 32
    assert sorted({t.label for t in cropped}) == list(ACTIONS)
    for take in cropped:
        assert take.joints == hhi.JOINTS
        assert take.a.positions.shape == take.b.positions.shape == (take.frames, 8, 3)
        assert take.fps == 30.0
        assert take.name == f"{take.label}/pair_{take.meta['pair']}_rec_{take.meta['rec']}"
        assert {"pair", "rec", "start", "end", "flag", "files"} <= set(take.meta)
        assert len(take.meta["files"]) == 2


@pytest.mark.needs_shared_data
def test_positions_are_metres_with_the_head_above_the_torso(cropped):
    j = hhi.JOINTS.index
    for take in cropped:
        for person in (take.a.positions, take.b.positions):
            torso_to_head = np.linalg.norm(person[:, j("head")] - person[:, j("torso")], axis=-1)
            assert 0.2 < np.median(torso_to_head) < 0.6
            shoulders = np.linalg.norm(person[:, j("left_shoulder")] - person[:, j("right_shoulder")], axis=-1)
            assert 0.15 < np.median(shoulders) < 0.5
            assert (person[:, j("head"), 1] > person[:, j("torso"), 1]).mean() > 0.99
            assert 0.9 < np.median(person[:, j("torso"), 1]) < 1.5  # above a floor at y = 0


@pytest.mark.needs_shared_data
def test_the_two_people_face_each_other_along_x(cropped):
    for take in cropped:
        a_root = root_position(take.a.positions, hhi.JOINTS)
        b_root = root_position(take.b.positions, hhi.JOINTS)
        assert np.median(a_root[:, 0]) < -0.3 and np.median(b_root[:, 0]) > 0.3
        towards_b = b_root - a_root
        towards_b /= np.linalg.norm(towards_b, axis=-1, keepdims=True)
        for positions, direction in ((take.a.positions, towards_b), (take.b.positions, -towards_b)):
            h = heading(positions, hhi.JOINTS)
            facing = np.stack([np.cos(h), -np.sin(h)], axis=-1)
            assert np.median((facing * direction).sum(axis=-1)) > 0.7, take.name


@pytest.mark.needs_shared_data
def test_handshakes_are_right_handed(cropped):
    # The one anatomical fact that fixes left/right (and the mirrored camera frame):
    # the two right hands are the closest pair of hands in every handshake.
    right, left = hhi.JOINTS.index("right_wrist"), hhi.JOINTS.index("left_wrist")
    for take in (t for t in cropped if t.label == "shaking"):
        a, b = take.a.positions, take.b.positions
        close = {(i, k): np.percentile(np.linalg.norm(a[:, i] - b[:, k], axis=-1), 10)
                 for i in (right, left) for k in (right, left)}
        assert min(close, key=close.get) == (right, right), take.name
        assert close[(right, right)] < 0.2


@pytest.mark.needs_shared_data
def test_resampled_to_30_fps_from_the_time_deltas(root, whole):
    for take in list(whole.values())[:6]:
        dt, _ = hhi.read_user_file(take.meta["files"][0])
        duration = dt[1:].sum()
        assert take.frames == int(np.floor(duration * 30 + 1e-9)) + 1
        assert take.meta["source_frames"] == len(dt)
        assert 29 < take.meta["source_fps"] < 33


@pytest.mark.needs_shared_data
def test_the_annotation_crop_is_a_window_of_the_whole_recording(root, cropped, whole):
    segments = hhi.read_annotations(root / "annotation.txt")
    assert len(segments) == 32
    for take in cropped:
        full = whole[take.name]
        segment = segments[(take.label, take.meta["pair"], take.meta["rec"])]
        assert (take.meta["start"], take.meta["end"], take.meta["flag"]) == (segment.start, segment.end, segment.flag)
        assert take.meta["cropped"] and not full.meta["cropped"]
        first = int(np.ceil(take.meta["start_s"] * 30 - 1e-9))
        np.testing.assert_allclose(take.a.positions, full.a.positions[first:first + take.frames])
        expected = (take.meta["end_s"] - take.meta["start_s"]) * 30
        assert abs(take.frames - expected) <= 1.01
        assert take.frames < full.frames


@pytest.mark.needs_shared_data
def test_one_action_folder_and_pair_selection(root):
    shaking = hhi.load_hhi(root / "shaking", pairs=[2, 3])
    assert [t.name for t in shaking] == ["shaking/pair_2_rec_0", "shaking/pair_2_rec_1", "shaking/pair_3_rec_0", "shaking/pair_3_rec_1"]
    assert hhi.is_hhi_folder(root) and hhi.is_hhi_folder(root / "waving")
    with pytest.raises(InputError, match="present: parachute, rocket, shaking, waving"):
        hhi.load_hhi(root, action="dancing")
    with pytest.raises(InputError, match=r"pairs \[7\] not present; present: \[1, 2, 3, 4\]"):
        hhi.load_hhi(root, pairs=[1, 7])


# --- small hand-written datasets -------------------------------------------------------------

def _line(dt: float, offset_x: float, facing: float) -> str:
    """One frame of a plausible person standing at camera x = offset_x (mm), facing -facing x."""
    torso = np.array([offset_x, -150.0, 1500.0])
    rel = {  # right side at +z for the person on the camera's right (see the module docstring)
        "torso": (0, 0, 0), "head": (0, 400, 0),
        "right_shoulder": (0, 180, 150 * facing), "left_shoulder": (0, 180, -150 * facing),
        "right_elbow": (0, -100, 170 * facing), "left_elbow": (0, -100, -170 * facing),
        "right_wrist": (-200 * facing, -200, 170 * facing), "left_wrist": (0, -350, -170 * facing),
    }
    values = np.concatenate([torso + np.array(rel[n]) for n in hhi.FILE_JOINTS])
    return f"{dt} 8 " + " ".join(f"{v:.3f}" for v in values)


def _dataset(folder, frames: int = 40, annotation: str = "s 1 0 5 30 1\n"):
    (folder / "shaking").mkdir(parents=True)
    (folder / "annotation.txt").write_text(annotation)
    for user, x, facing in ((1, 500.0, 1.0), (2, -500.0, -1.0)):
        lines = [_line(0.033, x, facing) for _ in range(frames)]
        (folder / "shaking" / f"pair_1_rec_0_user_{user}.txt").write_text("\n".join(lines) + "\n")
    return folder / "shaking" / "pair_1_rec_0_user_1.txt"


def test_a_small_dataset_loads_in_the_world_frame(tmp_path):
    _dataset(tmp_path)
    (take,) = hhi.load_hhi(tmp_path)
    assert take.name == "shaking/pair_1_rec_0"
    assert take.frames == int(np.floor(25 * 0.033 * 30 + 1e-9)) + 1  # lines 5..30 of the recording
    j = hhi.JOINTS.index
    a0, b0 = take.a.positions[0], take.b.positions[0]
    # User 1 (camera x = +0.5 m) is mirrored to -x and becomes A, facing B at +x.
    assert a0[j("torso"), 0] == pytest.approx(-0.5) and b0[j("torso"), 0] == pytest.approx(0.5)
    assert a0[j("torso"), 1] == pytest.approx(hhi.TORSO_HEIGHT_M)
    assert a0[j("head"), 1] - a0[j("torso"), 1] == pytest.approx(0.4)
    assert a0[j("right_wrist"), 0] > a0[j("torso"), 0]  # the right hand reaches towards B
    assert heading(take.a.positions[:1], hhi.JOINTS)[0] == pytest.approx(0.0, abs=1e-9)
    assert abs(heading(take.b.positions[:1], hhi.JOINTS)[0]) == pytest.approx(np.pi, abs=1e-9)


def test_tilted_camera_is_levelled(tmp_path):
    user_1 = _dataset(tmp_path)
    angle = np.radians(15)
    tilt = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)], [0, np.sin(angle), np.cos(angle)]])
    for user in (user_1, user_1.with_name("pair_1_rec_0_user_2.txt")):
        rows = np.loadtxt(user)
        rows[:, 2:] = (rows[:, 2:].reshape(-1, 8, 3) @ tilt.T).reshape(len(rows), -1)
        np.savetxt(user, rows, fmt="%.6f")
    (take,) = hhi.load_hhi(tmp_path)
    assert take.meta["level_deg"] == pytest.approx(15, abs=1e-6)
    j = hhi.JOINTS.index
    up = take.a.positions[0, j("head")] - take.a.positions[0, j("torso")]
    np.testing.assert_allclose(up, [0, 0.4, 0], atol=1e-9)


@pytest.mark.parametrize("change, problem, line", [
    (lambda t: t.replace(" 8 ", " 7 ", 1), "joint count '7', expected 8", 1),
    (lambda t: t.replace("1500.000", "15OO.000", 1), "bad number '15OO.000'", 1),
    (lambda t: t.rsplit(" ", 3)[0] + "\n", "23 values, expected 26", 40),  # last line cut short
    (lambda t: t.replace("0.033 8", "-0.033 8", 2), "time delta -0.033 must be positive", 2),
    (lambda t: "", "empty file: no frames", None),
])
def test_malformed_user_files_name_file_line_and_problem(tmp_path, change, problem, line):
    user_1 = _dataset(tmp_path)
    user_1.write_text(change(user_1.read_text()))
    with pytest.raises(InputError) as info:
        hhi.load_hhi(tmp_path)
    assert info.value.source == str(user_1)
    assert problem in info.value.problem
    assert info.value.line == line


def test_users_of_different_lengths_fail(tmp_path):
    user_1 = _dataset(tmp_path)
    user_2 = user_1.with_name("pair_1_rec_0_user_2.txt")
    user_2.write_text("\n".join(user_2.read_text().splitlines()[:-3]) + "\n")
    with pytest.raises(InputError, match="37 frames but pair_1_rec_0_user_1.txt has 40"):
        hhi.load_hhi(tmp_path)


def test_binary_garbage_and_missing_partner(tmp_path):
    user_1 = _dataset(tmp_path)
    user_1.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match="binary data"):
        hhi.load_hhi(tmp_path)
    user_1.unlink()
    with pytest.raises(InputError, match="user_1.txt: missing: a recording needs both users"):
        hhi.load_hhi(tmp_path)


@pytest.mark.parametrize("annotation, problem", [
    ("s 1 0 5\n", "expected 'action pair rec start end flag'"),
    ("x 1 0 5 30 1\n", "expected 'action pair rec start end flag'"),
    ("s 1 0 five 30 1\n", "expected integers"),
    ("s 1 0 30 5 1\n", "is not a frame range"),
])
def test_malformed_annotation(tmp_path, annotation, problem):
    _dataset(tmp_path, annotation=annotation)
    with pytest.raises(InputError) as info:
        hhi.load_hhi(tmp_path)
    assert info.value.source.endswith("annotation.txt") and info.value.line == 1
    assert problem in info.value.problem


def test_segment_beyond_the_recording_and_no_annotation(tmp_path):
    _dataset(tmp_path, annotation="s 1 0 5 80 1\n")
    with pytest.raises(InputError, match="segment end 80 beyond the file's 40 frames"):
        hhi.load_hhi(tmp_path)
    (tmp_path / "annotation.txt").write_text("w 1 0 5 30 1\n")
    with pytest.raises(InputError, match="no annotation for this recording"):
        hhi.load_hhi(tmp_path)
    assert hhi.load_hhi(tmp_path, crop=False)[0].frames == int(np.floor(39 * 0.033 * 30 + 1e-9)) + 1
