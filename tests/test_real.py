"""pipeline/evaluation/real.py and `vfriend eval real`: the labels, the raised-hand detector and the
facing measure on small synthetic inputs; the command on one real subject."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pipeline import body_frame, skeleton
from pipeline.errors import InputError
from pipeline.evaluation.real import ClipLabel, find_clips, heading_errors, label_heading, raised_hands
from pipeline.stream.offline import TrackedSequence
from pipeline.vision.camera import Camera
from service.cli import main


def test_clip_names_give_the_labels(tmp_path):
    label = ClipLabel.parse("S012_M_WAVE_WLK_RGT.avi")
    assert (label.subject, label.action, label.walking, label.facing) == ("S012", "WAVE", True, "RGT")
    with pytest.raises(InputError, match="BII Sneeze-Cough"):
        ClipLabel.parse("holiday.mp4")
    for name in ("S001_M_WAVE_STD_FCE.avi", "S001_M_WAVE_STD_FCE_HF.avi", "S002_F_STRE_WLK_LFT.avi", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    assert {s: [p.name for p in c] for s, c in find_clips(tmp_path).items()} == {
        "S001": ["S001_M_WAVE_STD_FCE.avi"], "S002": ["S002_F_STRE_WLK_LFT.avi"]}
    with pytest.raises(InputError, match="S003"):
        find_clips(tmp_path, subjects=["S003"])


def _body(width=60, height=200, arm=None):
    """A standing blob: head, shoulders, torso, legs; ``arm``: ``"beside"`` raises one hand beside the head."""
    mask = np.zeros((240, 200), bool)
    top, cx = 20, 100
    mask[top:top + 34, cx - 10:cx + 10] = True  # head and neck (17 % of the height, as in people)
    mask[top + 34:top + 110, cx - 25:cx + 25] = True  # shoulders and torso
    mask[top + 110:top + height, cx - 15:cx + 15] = True  # legs
    if arm == "beside":
        mask[top + 5:top + 45, cx + 30:cx + 38] = True  # forearm up beside the head
        mask[top + 38:top + 45, cx + 25:cx + 30] = True
    return mask


def test_a_hand_beside_the_head_is_raised_and_shoulders_are_not():
    hands, height = raised_hands(_body())
    assert height == 200 and len(hands) == 0
    hands, height = raised_hands(_body(arm="beside"))
    assert hands.shape == (1, 2)
    np.testing.assert_allclose(hands[0], [130, 25], atol=8)  # the top of the forearm, right of the head
    assert raised_hands(np.zeros((50, 50), bool))[0].shape == (0, 2)


def test_label_headings_point_at_the_camera_and_along_the_image_axis():
    camera = Camera.default(320, 240)  # at +z looking toward -z: image right is world +x
    root = np.array([[0.0, 0.0], [0.5, -1.0]])
    towards = label_heading(ClipLabel("x", "S001", "WAVE", False, "FCE"), camera, root)
    forward = np.stack([np.cos(towards), -np.sin(towards)], -1)  # (x, z) of the facing direction
    to_camera = camera.position[[0, 2]] - root
    np.testing.assert_allclose(forward, to_camera / np.linalg.norm(to_camera, axis=1, keepdims=True), atol=1e-9)
    right = label_heading(ClipLabel("x", "S001", "WAVE", False, "LFT"), camera, root)
    left = label_heading(ClipLabel("x", "S001", "WAVE", False, "RGT"), camera, root)
    uv_from, _ = camera.project(np.array([0.0, 1.0, 0.0]))
    uv_to, _ = camera.project(np.array([np.cos(right[0]), 1.0, -np.sin(right[0])]))
    assert uv_to[0] > uv_from[0] + 10  # facing LFT points to image right
    np.testing.assert_allclose(np.abs(body_frame.wrap_angle(right - left)), np.pi, atol=1e-9)


def test_heading_errors_compare_the_tracked_facing_with_the_label():
    camera = Camera.default(320, 240)
    label = ClipLabel("x", "S001", "WAVE", False, "FCE")
    roots = np.zeros((3, 2))
    expected = label_heading(label, camera, roots)
    headings = expected + np.radians([0.0, 30.0, 180.0])
    poses = np.zeros((3, skeleton.N_JOINTS, 3))
    tracked = TrackedSequence(poses, roots, headings, np.zeros(3, np.int64), np.ones(3), 10.0, camera)
    np.testing.assert_allclose(np.degrees(heading_errors(tracked, label)), [0.0, 30.0, 180.0], atol=1e-9)


@pytest.mark.slow
def test_eval_real_on_one_subject(shared_data, capsys):
    assert main(["eval", "real", str(shared_data / "video" / "biisc"), "--subjects", "S001", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert set(report) >= {"heading_ok", "hand_follow", "tracked", "raised_frames", "clips", "by_type", "subjects"}
    assert len(report["clips"]) == 12 and report["tracked"] >= 0.95
    wave = report["clips"]["S001_M_WAVE_STD_FCE"]
    assert wave["frames"] == 46 and 12 <= wave["raised_frames"] <= 30  # the wave shows in frames 13-30
    camera = report["subjects"]["S001"]["camera"]
    assert 1.7 <= camera["height_m"] <= 2.3 and 5 <= camera["pitch_deg"] <= 20
