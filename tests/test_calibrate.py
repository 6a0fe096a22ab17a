"""Camera calibration from silhouettes of people on the floor (pipeline/vision/calibrate.py)."""

import math

import numpy as np
import pytest

from pipeline import body_frame, skeleton
from pipeline.errors import InputError
from pipeline.mocap.synth import synthesize
from pipeline.vision.calibrate import (
    SilhouetteSpans,
    calibrate_from_silhouettes,
    camera_from,
    fit_camera,
    person_span,
    predicted_top,
    silhouette_spans,
)
from pipeline.vision.render import project_silhouette

WIDTH, HEIGHT = 320, 240


def focal(fov_deg: float, width: int = WIDTH) -> float:
    return 0.5 * width / math.tan(math.radians(fov_deg) / 2)


def walks(camera, n_people: int = 3, seed: int = 7, step: int = 6):
    """Silhouettes of ``n_people`` synthesised people (different statures), each walking from 6 m
    to 2.5 m in front of ``camera`` with nobody in view between them; and their statures."""
    takes = synthesize("handshake", takes=n_people, seed=seed)
    masks, statures = [], []
    blank = np.zeros((camera.height, camera.width), bool)
    rng = np.random.default_rng(seed)
    for take in takes:
        stature = skeleton.height(take.a.positions)
        statures.append(stature)
        local = body_frame.to_body_frame(take.a.positions[::step], skeleton.JOINTS)[0]
        z = np.linspace(-2.0, 1.5, len(local))  # the camera stands at z = 4
        x = rng.uniform(-0.8, 0.8) + 0.3 * np.sin(np.linspace(0, 3, len(local)))
        for pose, xi, zi in zip(local, x, z):
            world = body_frame.from_body_frame(pose, np.array([xi, zi]), rng.uniform(-np.pi, np.pi))
            masks.append(project_silhouette(world, camera, stature))
        masks.append(blank)
    return masks, np.array(statures)


@pytest.mark.parametrize("height, pitch_deg, fov_deg", [(2.4, 18.0, 60.0), (1.6, 8.0, 55.0), (2.0, 15.0, 65.0)])
def test_recovers_a_known_camera(height, pitch_deg, fov_deg):
    truth = camera_from(WIDTH, HEIGHT, height, math.radians(pitch_deg), focal(fov_deg), origin=(0.3, -4.0))
    masks, statures = walks(truth)
    camera, report = calibrate_from_silhouettes(masks, stature=float(statures.mean()))
    assert report["people"] == 3  # split at the empty frames
    assert abs(report["height_m"] - height) < 0.15
    assert abs(report["pitch_deg"] - pitch_deg) < 3.0
    assert abs(camera.position[1] - height) < 0.15
    # Each person's own stature is recovered up to the common scale of the assumed mean.
    assert np.allclose(np.array(report["statures"]) / np.mean(report["statures"]), statures / statures.mean(), atol=0.02)
    # The world origin is on the floor among the feet seen, in front of the camera (as the default camera has it).
    forward = camera.rotation[2]
    assert forward[2] < -0.5 and abs(forward[0]) < 1e-9
    assert camera.to_camera(np.zeros(3))[2] > 2.0


def test_people_of_different_statures_do_not_bend_the_field_of_view():
    """Taken all for one stature, a 1.6 m and a 1.9 m person would pull the fit far off."""
    truth = camera_from(WIDTH, HEIGHT, 2.3, math.radians(18.0), focal(50.0), origin=(0.0, -4.0))
    masks, statures = walks(truth, n_people=4, seed=5)
    assert statures.max() - statures.min() > 0.2
    _, report = calibrate_from_silhouettes(masks, stature=float(statures.mean()))
    assert abs(report["height_m"] - 2.3) < 0.2
    assert abs(report["pitch_deg"] - 18.0) < 4.0
    assert 40.0 < report["fov_deg"] < 70.0


def test_formula_matches_the_camera_projection():
    camera = camera_from(WIDTH, HEIGHT, 2.1, math.radians(15.0), focal(58.0), origin=(0.5, -3.0))
    feet = np.array([[0.2, 0.0, -1.0], [-0.5, 0.0, 0.5], [1.0, 0.0, 1.2]])
    heads = feet + [0.0, 1.72, 0.0]
    (uv_feet, _), (uv_heads, _) = camera.project(feet), camera.project(heads)
    top = predicted_top(uv_feet[:, 1], 2.1, math.radians(15.0), camera.fy, camera.cy, 1.72)
    assert np.allclose(top, uv_heads[:, 1], atol=1e-6)
    assert np.allclose(camera.back_project_floor(uv_feet), feet, atol=1e-6)


def test_one_distance_leaves_the_field_of_view_to_its_prior():
    """People who never change their distance from the camera cannot tell its focal length."""
    truth = camera_from(WIDTH, HEIGHT, 2.0, math.radians(12.0), focal(60.0), origin=(0.0, -4.0))
    masks = [project_silhouette(skeleton.rest_pose(1.7, root=(x, 0.0), heading=h), truth, 1.7)
             for x, h in zip(np.linspace(-1.0, 1.0, 12), np.linspace(0, 3, 12))]
    _, report = calibrate_from_silhouettes(masks, stature=1.7, fov_prior_deg=(60.0, 15.0))
    assert report["fov_data_sd_deg"] > 15.0  # the data alone do not pin it down ...
    assert abs(report["fov_deg"] - 60.0) < 5.0  # ... so the prior decides
    assert report["distance_m"][1] - report["distance_m"][0] < 0.5


def box_mask(boxes, shape=(HEIGHT, WIDTH)):
    mask = np.zeros(shape, bool)
    for x0, y0, x1, y1 in boxes:
        mask[y0:y1 + 1, x0:x1 + 1] = True
    return mask


def test_person_span_edges_and_feet():
    mask = box_mask([(100, 40, 130, 200)])
    mask[200, 100:110] = False  # the lowest row's foreground is 110..130: feet at column 120
    top, bottom, column = person_span(mask)
    assert (top, bottom, column) == (39.5, 200.5, 120.0)


def test_person_span_joins_a_cut_off_head_and_rejects_what_is_not_one_whole_person():
    body, head = (100, 60, 130, 200), (108, 40, 122, 55)
    assert person_span(box_mask([body, head]))[0] == 39.5  # the head's blob belongs to the person
    assert person_span(box_mask([body, (200, 60, 230, 200)])) is None  # a second person beside
    assert person_span(box_mask([(100, 0, 130, 200)])) is None  # cut by the top edge
    assert person_span(box_mask([(100, 60, 130, 239)])) is None  # feet cut by the bottom edge
    assert person_span(box_mask([(100, 100, 110, 115)])) is None  # too small to measure
    assert person_span(box_mask([(20, 100, 220, 200)])) is None  # wider than tall: not upright
    assert person_span(np.zeros((HEIGHT, WIDTH), bool)) is None


def test_spans_count_people_between_empty_frames_or_take_labels():
    person, empty = box_mask([(100, 40, 130, 200)]), np.zeros((HEIGHT, WIDTH), bool)
    spans = silhouette_spans([person, person, empty, person, empty, empty, person])
    assert spans.frames.tolist() == [0, 1, 3, 6] and spans.person.tolist() == [0, 0, 1, 2]
    spans = silhouette_spans([person, person, person], people=[5, 9, 5])
    assert spans.person.tolist() == [0, 1, 0] and spans.n_people == 2


def test_too_few_usable_frames_is_an_input_error():
    masks = [box_mask([(100, 0, 130, 200)])] * 20  # all cut off at the top
    with pytest.raises(InputError, match="found 0 frame"):
        calibrate_from_silhouettes(masks)
    spans = SilhouetteSpans(*(np.zeros(6) for _ in range(3)), np.zeros(6), np.zeros(6, np.int64), 6)
    with pytest.raises(InputError, match="stature"):
        fit_camera(spans, WIDTH, HEIGHT, stature=17.0)


def test_jackknife_shows_when_one_visit_carries_the_fit():
    """Walkers at many distances pin the camera down whichever of them is left out; when only
    one visit walks and the others stand at one distance, refitting without that visit moves
    the camera far, though the curvature of the full fit looks confident."""
    truth = camera_from(WIDTH, HEIGHT, 2.4, math.radians(18.0), focal(60.0), origin=(0.3, -4.0))
    masks, statures = walks(truth)
    _, report = calibrate_from_silhouettes(masks, stature=float(statures.mean()))
    assert report["jackknife_sd"]["visits"] == 3 and report["jackknife_sd"]["height_m"] < 0.15

    blank = np.zeros((HEIGHT, WIDTH), bool)
    standing = []
    for z in (0.0, 0.1):  # two visitors who stand at one distance, at several places across
        standing += [project_silhouette(skeleton.rest_pose(1.7, root=(x, z), heading=h), truth, 1.7)
                     for x, h in zip(np.linspace(-1.0, 1.0, 10), np.linspace(0, 3, 10))] + [blank]
    walker, _ = walks(truth, n_people=1)
    _, fragile = calibrate_from_silhouettes(standing + walker, stature=1.7)
    assert fragile["people"] == 3
    assert fragile["jackknife_sd"]["height_m"] > 2 * fragile["sd"]["height_m"]  # measured 0.43 against 0.13
    # Too few visits to leave one out.
    _, two = calibrate_from_silhouettes(walks(truth, n_people=2)[0], stature=1.7)
    assert two["jackknife_sd"] is None
