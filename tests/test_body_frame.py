import numpy as np
import pytest

from pipeline import body_frame, skeleton


def test_round_trip_through_the_body_frame():
    pose = skeleton.rest_pose(1.7, root=(0.4, -1.0), heading=2.5)
    local, root, angle = body_frame.to_body_frame(pose)
    assert root == pytest.approx([0.4, -1.0])
    assert angle == pytest.approx(2.5)
    assert local == pytest.approx(skeleton.rest_pose(1.7), abs=1e-12)
    assert body_frame.from_body_frame(local, root, angle) == pytest.approx(pose)


def test_upper_body_joint_set_uses_torso_and_shoulders():
    joints = ("torso", "head", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist")
    full = skeleton.rest_pose(1.8, root=(1.0, 2.0), heading=-0.5)
    upper = full[[skeleton.INDEX[n] if n != "torso" else skeleton.INDEX["neck"] for n in joints]]
    assert body_frame.root_position(upper, joints) == pytest.approx([1.0, 2.0])
    assert body_frame.heading(upper, joints) == pytest.approx(-0.5)


def test_partner_expressed_in_the_reference_frame():
    a = skeleton.rest_pose(1.8, root=(-0.5, 0.0), heading=0.0)
    b = skeleton.rest_pose(1.7, root=(0.5, 0.0), heading=np.pi)
    b_in_a = body_frame.relative_to(b, a)
    assert body_frame.root_position(b_in_a) == pytest.approx([1.0, 0.0], abs=1e-9)
    assert abs(abs(body_frame.heading(b_in_a)) - np.pi) < 1e-9


def test_missing_joints_are_reported():
    with pytest.raises(ValueError, match="root joint"):
        body_frame.root_position(np.zeros((2, 3)), ("a", "b"))
