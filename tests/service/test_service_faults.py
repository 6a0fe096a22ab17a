"""Faults found by trying the service as a new user and an operator would (issue 15's list), each refused clearly."""

from __future__ import annotations

import numpy as np
from service_helpers import upload, write_video


def test_a_one_frame_video_is_refused_at_upload_naming_the_clients_file(server, client, tmp_path):
    one = write_video(tmp_path / "one.mp4", [np.full((120, 160, 3), 100, np.uint8)], 15.0)
    before = client.get("/v1/jobs").json()["total"]
    response = upload(client, one, filename="holiday.mp4")
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert error["code"] == "invalid_video" and error["field"] == "video"
    assert "'holiday.mp4'" in error["message"] and "at least 2" in error["message"]
    assert str(server.data_dir) not in error["message"]
    assert client.get("/v1/jobs").json()["total"] == before, "no job is made"
