import numpy as np
import pytest

from pipeline import skeleton
from pipeline.evaluation import metrics as evaluate


def test_mpjpe_and_pck_on_known_offsets():
    truth = np.zeros((4, 3, 3))
    pred = truth.copy()
    pred[..., 0] = 0.1
    pred[:, 0, 0] = 0.3
    assert evaluate.mpjpe(pred, truth) == pytest.approx((0.1 * 2 + 0.3) / 3)
    assert evaluate.pck(pred, truth, 0.15) == pytest.approx(2 / 3)
    with pytest.raises(ValueError):
        evaluate.mpjpe(pred[:2], truth)


def test_bone_length_cv_zero_for_rigid_motion_and_positive_when_stretched():
    pose = skeleton.rest_pose(1.8)
    motion = np.stack([skeleton.to_world(skeleton.to_local(pose, np.zeros(2), 0.0), (t * 0.01, 0.0), t * 0.05) for t in range(20)])
    edges = skeleton.edges_for(skeleton.JOINTS)
    assert len(edges) == 13
    assert evaluate.bone_length_cv(motion, edges) < 1e-9
    motion[10, skeleton.INDEX["left_wrist"], 1] -= 0.1
    assert evaluate.bone_length_cv(motion, edges) > 0.01


def test_edges_for_an_upper_body_joint_set():
    joints = ("torso", "head", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist")
    edges = skeleton.edges_for(joints)
    named = {(joints[p], joints[c]) for p, c in edges}
    assert ("left_shoulder", "left_elbow") in named and ("torso", "head") in named and ("torso", "right_shoulder") in named
    assert len(edges) == 7


def test_jerk_is_zero_for_constant_acceleration():
    t = np.arange(30)[:, None, None] / 30.0
    motion = np.broadcast_to(0.5 * 2.0 * t**2, (30, 2, 3)).copy()
    assert evaluate.jerk(motion, 30) == pytest.approx(0.0, abs=1e-6)


def test_foot_skating_measures_a_sliding_planted_foot():
    pose = skeleton.rest_pose(1.7)
    still = np.repeat(pose[None], 30, axis=0)
    assert evaluate.foot_skating(still, 30)["slide_mm_per_frame"] == pytest.approx(0.0)
    sliding = still.copy()
    sliding[:, :, 0] += np.arange(30)[:, None] * 0.01  # 1 cm per frame, feet on the floor
    assert evaluate.foot_skating(sliding, 30)["slide_mm_per_frame"] == pytest.approx(10.0)


def test_hand_distance_and_contact_frame():
    a = np.zeros((5, 14, 3))
    b = np.ones((5, 14, 3))
    b[3, skeleton.INDEX["right_wrist"]] = a[3, skeleton.INDEX["left_wrist"]] + [0.02, 0, 0]
    assert evaluate.contact_frame(a, b, skeleton.JOINTS) == 3
    assert evaluate.hand_distance(a, b, skeleton.JOINTS)[3] == pytest.approx(0.02)


def test_facing_shares_against_the_line_of_sight():
    camera = np.array([0.0, 1.5, 4.5])  # the person at the origin is seen looking along -z
    headings = np.array([np.pi / 2, np.pi / 2 + 0.5, -np.pi / 2, 0.0, np.pi, np.nan])  # 0 faces +x
    roots = np.zeros((6, 2))
    shares = evaluate.facing_shares(roots, headings, camera)
    assert shares == {"frames": 5, "away": 0.4, "camera": 0.2, "sideways": 0.4}
    # Seen from the side (camera on +x), facing -z is sideways and facing -x is away.
    assert evaluate.facing_shares(roots[:2], np.array([np.pi / 2, np.pi]), [5.0, 1.5, 0.0])["away"] == 0.5
    assert evaluate.facing_shares(roots[:1], np.array([np.nan]), camera)["away"] is None
