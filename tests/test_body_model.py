"""The cone body model's sample points and its silhouette likelihood."""

import cv2
import numpy as np
import pytest

from pipeline import body_frame, skeleton
from pipeline.errors import InputError
from pipeline.vision import body_model as bm
from pipeline.vision.camera import Camera
from pipeline.vision.render import project_silhouette

STATURE = 1.75


@pytest.fixture(scope="module")
def camera():
    return Camera.default(320, 240)


def _walking_pose(root=(0.2, -0.1), heading=0.6):
    """A rest pose with the left leg forward and the right arm forward (body frame), placed in the world."""
    local = skeleton.rest_pose(STATURE)
    for joint, dx in (("left_knee", 0.12), ("left_ankle", 0.22), ("right_elbow", 0.10), ("right_wrist", 0.25)):
        local[skeleton.INDEX[joint], 0] += dx
    return body_frame.from_body_frame(local, np.asarray(root, float), heading)


@pytest.fixture(scope="module")
def scene(camera):
    pose = _walking_pose()
    return pose, bm.Observation.from_silhouette(project_silhouette(pose, camera, STATURE), camera)


def test_vectorised_cost_equals_the_one_pose_reference(scene):
    pose, obs = scene
    body = bm.ConeBodyModel(STATURE)
    rng = np.random.default_rng(0)
    poses = pose[None] + rng.normal(0.0, 0.08, (40, 14, 3))
    poses[0] = pose
    poses[1] = pose + np.array([5.0, 0.0, 0.0])  # far outside the image
    likelihood = bm.Likelihood(body)
    terms = likelihood.terms(poses, obs)
    reference = np.array([bm.cost_reference(p, obs, body) for p in poses])
    np.testing.assert_allclose(terms.total, reference, rtol=0, atol=1e-9)
    assert bm.cost(poses, obs, body) == pytest.approx(terms.total, abs=1e-12)
    assert len(np.unique(np.round(reference, 6))) > 30  # the poses really differ
    # Without the far pose every point lies on the padded maps: the path without clamping.
    np.testing.assert_allclose(likelihood(np.delete(poses, 1, axis=0), obs), np.delete(reference, 1), rtol=0, atol=1e-9)


def test_the_true_pose_costs_least(scene):
    pose, obs = scene
    body = bm.ConeBodyModel(STATURE)
    local, root, heading = body_frame.to_body_frame(pose)
    ray = root - obs.camera.position[[0, 2]]
    ray /= np.linalg.norm(ray)
    across = np.array([-ray[1], ray[0]])
    arm_up = local.copy()
    arm_up[skeleton.INDEX["left_wrist"]] = arm_up[skeleton.INDEX["left_elbow"]] + [0.0, 0.25, 0.0]
    legs_together = local.copy()
    for joint in ("left_knee", "left_ankle"):
        legs_together[skeleton.INDEX[joint], 0] = 0.0
    candidates = {
        "truth": pose,
        "10 cm across the view": body_frame.from_body_frame(local, root + 0.1 * across, heading),
        "20 cm nearer": body_frame.from_body_frame(local, root - 0.2 * ray, heading),
        "20 cm farther": body_frame.from_body_frame(local, root + 0.2 * ray, heading),
        "turned 45 degrees": body_frame.from_body_frame(local, root, heading + np.pi / 4),
        "forearm raised": body_frame.from_body_frame(arm_up, root, heading),
        "legs together": body_frame.from_body_frame(legs_together, root, heading),
    }
    costs = dict(zip(candidates, bm.cost(np.array(list(candidates.values())), obs, body)))
    assert min(costs, key=costs.get) == "truth", costs


def test_terms_of_a_good_and_a_misplaced_model(scene):
    pose, obs = scene
    body = bm.ConeBodyModel(STATURE)
    beside = pose + np.array([1.0, 0.0, 0.0])  # next to the person, still in view
    terms = bm.Likelihood(body).terms(np.stack([pose, beside]), obs)
    assert terms.inside[0] < 0.02 and terms.coverage[0] > 0.85 and terms.extent[0] < 0.1
    assert terms.inside[1] > 0.9 and terms.coverage[1] == 0.0 and terms.extent[1] > 0.5
    assert np.all((terms.total >= 0) & (terms.total <= 1))


def test_model_extent_matches_the_rendered_silhouette(scene, camera):
    pose, _ = scene
    for width in (160, 320):
        obs = bm.Observation.from_silhouette(project_silhouette(pose, camera, STATURE), camera, working_width=width)
        extent = bm.ConeBodyModel(STATURE).extents(pose[None], obs.camera)[0]
        np.testing.assert_allclose(extent, obs.extent, atol=1.0 * width / 160)


def test_sample_points_lie_inside_their_cone(camera):
    # A vertical shank seen straight on: interior points within the cone's width, outline at it.
    pose = skeleton.rest_pose(STATURE, root=(0.0, 0.0))
    body = bm.ConeBodyModel(STATURE, outline_segments=("left_shank",))
    interior, outline = body.sample_points(pose[None], camera)
    start, axis, normal, half_width = body.cones(pose[None], camera)
    k = [s.name for s in skeleton.SEGMENTS].index("left_shank")
    per_cone = body.n_along * body.n_across
    points = interior[0, k * per_cone:(k + 1) * per_cone]
    offset = points - start[0, k]
    along = offset @ axis[0, k] / (axis[0, k] @ axis[0, k])
    across = np.abs(offset @ normal[0, k])
    width = half_width[0, k, 0] + along * (half_width[0, k, 1] - half_width[0, k, 0])
    assert np.all((along > 0) & (along < 1)) and np.all(across < width)
    offset = outline[0] - start[0, k]
    along = offset @ axis[0, k] / (axis[0, k] @ axis[0, k])
    width = half_width[0, k, 0] + along * (half_width[0, k, 1] - half_width[0, k, 0])
    np.testing.assert_allclose(np.abs(offset @ normal[0, k]), width)
    assert interior.shape == (1, body.n_interior, 2) and outline.shape == (1, body.n_outline, 2)


def test_empty_silhouette_gives_the_worst_cost(camera):
    obs = bm.Observation.from_silhouette(np.zeros((240, 320), bool), camera)
    assert obs.empty and obs.bbox is None
    pose = skeleton.rest_pose(STATURE)
    body = bm.ConeBodyModel(STATURE)
    assert bm.cost(pose[None], obs, body) == pytest.approx([1.0])
    assert bm.cost_reference(pose, obs, body) == pytest.approx(1.0)


def test_observation_geometry(scene, camera):
    pose, obs = scene
    assert obs.camera.width == 160 and obs.camera.height == 120
    foot = camera.back_project_floor(obs.bottom_centre)
    ankles = pose[[skeleton.INDEX["left_ankle"], skeleton.INDEX["right_ankle"]]]
    assert np.linalg.norm(foot[[0, 2]] - ankles[:, [0, 2]].mean(axis=0)) < 0.3
    assert foot[1] == pytest.approx(0.0)
    # The working camera sees a world point where the full camera does, scaled.
    full, _ = camera.project(pose)
    work, _ = obs.camera.project(pose)
    np.testing.assert_allclose(work, (full + 0.5) * 0.5 - 0.5, atol=1e-9)


def test_specks_of_noise_do_not_stretch_the_person_box(scene, camera):
    pose, clean = scene
    noisy = project_silhouette(pose, camera, STATURE)
    noisy[5:7, 300:303] = True  # a few pixels of noise far from the person
    obs = bm.Observation.from_silhouette(noisy, camera)
    assert obs.bbox == clean.bbox
    np.testing.assert_array_equal(obs.extent, clean.extent)


def test_vectorised_cost_equals_the_reference_with_a_margin(scene, camera):
    pose, _ = scene
    obs = bm.Observation.from_silhouette(project_silhouette(pose, camera, STATURE), camera, margin=1.5)
    assert obs.margin == pytest.approx(0.75)  # working pixels, half the full resolution
    body = bm.ConeBodyModel(STATURE)
    poses = pose[None] + np.random.default_rng(1).normal(0.0, 0.05, (20, 14, 3))
    reference = np.array([bm.cost_reference(p, obs, body) for p in poses])
    np.testing.assert_allclose(bm.cost(poses, obs, body), reference, rtol=0, atol=1e-9)
    plain = bm.Observation.from_silhouette(project_silhouette(pose, camera, STATURE), camera)
    assert not np.allclose(bm.cost(poses, plain, body), reference, atol=1e-3)


def test_trails_and_spurs_do_not_move_the_person_box(scene, camera):
    # What Horprasert leaves on compressed video: a one-pixel trail under the feet (a contact
    # shadow) and a spur off the back. Left in, the trail moves the bottom edge 8 px down,
    # which is 40 cm toward the camera at this distance.
    pose, clean = scene
    ragged = project_silhouette(pose, camera, STATURE)
    x0, y0, x1, y1 = clean.bbox
    foot = int(np.flatnonzero(ragged[y1])[0])
    ragged[y1 + 1:y1 + 9, foot] = True
    ragged[(y0 + y1) // 2, x0 - 6:x0] = True
    raw = bm.Observation.from_silhouette(ragged, camera, open_size=0)
    assert raw.bbox[3] == y1 + 8 and raw.bbox[0] == x0 - 6
    opened = bm.Observation.from_silhouette(ragged, camera)
    np.testing.assert_allclose(opened.bbox, clean.bbox, atol=1)
    np.testing.assert_allclose(opened.extent, clean.extent, atol=0.5)
    # Opening moves the edges of an exact silhouette by less than a pixel.
    exact = bm.Observation.from_silhouette(project_silhouette(pose, camera, STATURE), camera, open_size=0)
    np.testing.assert_allclose(clean.extent, exact.extent, atol=0.5)


def test_the_margin_puts_an_inflated_silhouette_at_the_right_distance(scene, camera):
    # A silhouette one pixel wider all round than the body (as background subtraction leaves
    # it) looks nearer; with margin=1 the cost along the line of sight is least at the truth.
    pose, _ = scene
    body = bm.ConeBodyModel(STATURE)
    local, root, heading = body_frame.to_body_frame(pose)
    ray = root - camera.position[[0, 2]]
    ray /= np.linalg.norm(ray)
    shifts = np.linspace(-0.3, 0.3, 13)
    poses = np.array([body_frame.from_body_frame(local, root + d * ray, heading) for d in shifts])
    inflated = cv2.dilate(project_silhouette(pose, camera, STATURE).view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    ignored = bm.cost(poses, bm.Observation.from_silhouette(inflated, camera, margin=0.0), body)
    allowed = bm.cost(poses, bm.Observation.from_silhouette(inflated, camera, margin=1.0), body)
    assert shifts[np.argmin(ignored)] <= -0.05
    assert abs(shifts[np.argmin(allowed)]) < 0.03


def test_outline_offset_measures_how_far_a_silhouette_reaches_beyond_the_body(scene, camera):
    pose, _ = scene
    exact = project_silhouette(pose, camera, STATURE)
    assert abs(bm.outline_offset(exact, pose, camera, STATURE)) < 0.1
    inflated = cv2.dilate(exact.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    assert bm.outline_offset(inflated, pose, camera, STATURE) == pytest.approx(1.0, abs=0.15)
    eroded = cv2.erode(exact.view(np.uint8), np.ones((3, 3), np.uint8)).view(bool)
    assert bm.outline_offset(eroded, pose, camera, STATURE) == pytest.approx(-1.0, abs=0.15)
    # A limb in the wrong place costs about as many pixels on each side.
    local, root, heading = body_frame.to_body_frame(pose)
    local[skeleton.INDEX["right_wrist"]] = local[skeleton.INDEX["right_elbow"]] + [0.0, 0.25, 0.0]
    assert abs(bm.outline_offset(inflated, body_frame.from_body_frame(local, root, heading), camera, STATURE) - 1.0) < 0.3
    assert np.isnan(bm.outline_offset(exact, pose + [0.0, 0.0, 10.0], camera, STATURE))  # behind the camera


def test_bad_inputs_are_reported(camera):
    with pytest.raises(InputError, match="silhouette"):
        bm.Observation.from_silhouette(np.zeros((120, 160), bool), camera)
    with pytest.raises(InputError, match="stature"):
        bm.ConeBodyModel(-1.0)
    with pytest.raises(InputError, match="weights"):
        bm.ConeBodyModel(STATURE, weights=(1.0, 1.0))
    with pytest.raises(InputError, match="outline_segments"):
        bm.ConeBodyModel(STATURE, outline_segments=("tail",))


def test_with_stature_keeps_the_settings_and_scales_the_cones():
    body = bm.ConeBodyModel(STATURE, n_along=4, n_across=2, outline_segments=("left_shank", "head"),
                            weights=(1.0, 0.5, 2.0, 1.0))
    taller = body.with_stature(1.1 * STATURE)
    assert taller.stature == pytest.approx(1.1 * STATURE)
    assert (taller.n_along, taller.n_across, taller.weights) == (4, 2, (1.0, 0.5, 2.0, 1.0))
    np.testing.assert_array_equal(taller.outline_index, body.outline_index)
    np.testing.assert_allclose(taller.radii, 1.1 * body.radii)
