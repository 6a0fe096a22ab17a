import numpy as np
import pytest

from pipeline import skeleton as sk


def test_body_has_14_vertices_and_16_segments():
    assert sk.N_JOINTS == 14
    assert sk.N_SEGMENTS == 16
    assert sk.SEGMENT_RADII.shape == (16, 2)
    # every tree edge is a segment
    edges = {frozenset((s.start, s.end)) for s in sk.SEGMENTS}
    for child, parent in enumerate(sk.PARENTS):
        if parent >= 0:
            assert frozenset((child, parent)) in edges
    assert sk.PARENTS.count(-1) == 1


def test_mirror_is_an_involution_swapping_sides():
    mirror = np.array(sk.MIRROR)
    assert (mirror[mirror] == np.arange(sk.N_JOINTS)).all()
    assert sk.JOINTS[sk.MIRROR[sk.INDEX["left_wrist"]]] == "right_wrist"


@pytest.mark.parametrize("stature", [1.55, 1.75, 1.95])
def test_rest_pose_height_facing_and_floor(stature):
    pose = sk.rest_pose(stature, root=(0.3, -0.2), heading=0.7)
    assert sk.height(pose) == pytest.approx(stature, rel=1e-6)
    assert float(sk.heading_angle(pose)) == pytest.approx(0.7)
    assert sk.pelvis(pose)[[0, 2]] == pytest.approx([0.3, -0.2])
    ankles = pose[[sk.INDEX["left_ankle"], sk.INDEX["right_ankle"]], 1]
    assert ankles == pytest.approx(sk.ANKLE_HEIGHT * stature)
    # the person's left is on their left: facing +x rotated by 0.7, left is 90° anticlockwise seen from above
    forward = sk.facing(pose)
    left = pose[sk.INDEX["left_shoulder"]] - pose[sk.INDEX["right_shoulder"]]
    assert np.cross(forward, left)[1] > 0


def test_to_local_inverts_to_world():
    rng = np.random.default_rng(0)
    local = rng.normal(size=(5, 14, 3))
    root = rng.normal(size=(5, 2))
    heading = rng.uniform(-3, 3, size=5)
    back = sk.to_local(sk.to_world(local, root, heading), root, heading)
    assert np.allclose(back, local)


def test_bone_lengths_scale_with_height():
    short, tall = sk.rest_pose(1.5), sk.rest_pose(1.9)
    assert np.allclose(sk.bone_lengths(tall) / sk.bone_lengths(short), 1.9 / 1.5)
