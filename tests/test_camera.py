import json

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.vision.camera import Camera


def test_default_camera_sees_a_person_at_the_origin():
    cam = Camera.default(320, 240)
    assert cam.position == pytest.approx([0, 1.5, 4.5])
    uv, depth = cam.project(np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 1.9, 0.0]]))
    assert uv[0] == pytest.approx([160, 120])  # the look-at target is the image centre
    assert (depth > 0).all()
    assert uv[1, 1] > uv[0, 1] > uv[2, 1]  # y up in the world is up in the image
    assert (uv[:, 1] > 0).all() and (uv[:, 1] < 240).all()
    # +x in the world is to the right in the image
    right, _ = cam.project(np.array([1.0, 1.0, 0.0]))
    assert right[0] > 160


def test_floor_back_projection_inverts_projection():
    cam = Camera.default(640, 480)
    points = np.array([[0.5, 0.0, -1.0], [-1.2, 0.0, 0.7]])
    uv, _ = cam.project(points)
    assert cam.back_project_floor(uv) == pytest.approx(points, abs=1e-9)


def test_json_round_trip_and_scaling(tmp_path):
    cam = Camera.default(320, 240)
    cam.save(tmp_path / "camera.json")
    loaded = Camera.load(tmp_path / "camera.json")
    assert loaded.to_dict() == cam.to_dict()
    big = cam.scaled(640, 480)
    p = np.array([0.3, 1.2, 0.1])
    assert big.project(p)[0] == pytest.approx(2 * cam.project(p)[0])


@pytest.mark.parametrize("change, field", [
    ({"width": 0}, "width"), ({"fx": -1.0}, "fx"), ({"rotation": [[1, 0], [0, 1]]}, "rotation"),
    ({"rotation": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}, "rotation"), ({"translation": "x"}, "translation"),
])
def test_bad_camera_files_name_the_field(tmp_path, change, field):
    data = Camera.default().to_dict() | change
    path = tmp_path / "camera.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=field):
        Camera.load(path)


def test_camera_file_that_is_not_json(tmp_path):
    path = tmp_path / "camera.json"
    path.write_bytes(b"\x00\xffnot json")
    with pytest.raises(InputError, match="camera.json"):
        Camera.load(path)
