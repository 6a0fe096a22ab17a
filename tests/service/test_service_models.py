"""Models against a real server: built-ins trained on first start, synthesised and uploaded models, bad uploads."""

from __future__ import annotations

import pytest
from service_helpers import upload, wait_job, wait_model

#: Every test here talks to a real server (the shared one starts in ~15 s: it trains the built-in models).
pytestmark = pytest.mark.slow


def test_readyz_is_503_until_the_builtin_models_are_built(shared, client):
    assert shared.first_readyz == 503, "a fresh data dir starts with the built-in models still training"
    assert shared.readyz_history[-1] == 200
    body = client.get("/readyz").json()
    assert body["ready"] is True and body["models"] == {"handshake": "ready", "push": "ready", "pull": "ready"}


def test_builtin_models_are_listed_ready_and_cached(server, client):
    models = {m["id"]: m for m in client.get("/v1/models").json()["models"]}
    for action in ("handshake", "push", "pull"):
        model = models[f"synth-{action}"]
        assert model["builtin"] and model["state"] == "ready" and model["action"] == action
        assert model["meta"]["takes"] == 4 and 20 <= model["meta"]["n_states"] <= 40, "states chosen by BIC in 20-40"
        assert (server.data_dir / "models" / f"synth-{action}.npz").is_file()
        assert (server.data_dir / "models" / f"synth-{action}.json").is_file(), "the recipe the cache is checked against"
    response = client.delete("/v1/models/synth-push")
    assert response.status_code == 409 and response.json()["error"]["code"] == "builtin_model"


def test_synthesised_model_trains_in_the_background(client):
    response = client.post("/v1/models", json={"synth": "push", "takes": 2, "seed": 3})
    assert response.status_code == 202, response.text
    created = response.json()
    assert created["state"] in ("training", "ready") and created["builtin"] is False
    model = wait_model(client, created["id"])
    assert model["state"] == "ready", model["error"]
    assert model["action"] == "push" and model["meta"]["takes"] == 2 and model["meta"]["seed"] == 3
    assert client.get(created["status_url"]).json() == model
    assert client.delete(created["status_url"]).status_code == 204
    assert client.get(created["status_url"]).status_code == 404
    assert client.delete(created["status_url"]).status_code == 404


@pytest.mark.parametrize("body, field", [
    ({"synth": "dance"}, "synth"),
    ({"synth": "push", "takes": 0}, "takes"),
    ({"synth": "push", "takes": "many"}, "takes"),
    ({"synth": "push", "colour": "red"}, "colour"),
    ({}, "synth"),
])
def test_bad_synth_requests_name_the_field(client, body, field):
    response = client.post("/v1/models", json=body)
    assert response.status_code == 422
    assert response.json()["error"]["field"] == field


def test_bad_model_requests(client):
    response = client.post("/v1/models", content=b"synth=push", headers={"content-type": "text/plain"})
    assert response.status_code == 415 and response.json()["error"]["code"] == "unsupported_media_type"
    response = client.post("/v1/models", content=b"{not json", headers={"content-type": "application/json"})
    assert response.status_code == 422
    response = client.post("/v1/models", files={"file": ("notes.txt", b"hello", "text/plain")})
    assert response.status_code == 415 and response.json()["error"]["field"] == "file"
    response = client.post("/v1/models", data={"name": "no file"}, files={"other": ("x.npz", b"x")})
    assert response.status_code == 422 and response.json()["error"]["field"] == "file"
    response = client.post("/v1/models", data={"seed": "x"}, files={"file": ("a.npz", b"x")})
    assert response.status_code == 422 and response.json()["error"]["field"] == "seed"
    assert client.get("/v1/models/no-such-model").status_code == 404


def test_native_npz_upload_trains_and_runs_a_job(server, client, media):
    with open(media.npz, "rb") as f:
        response = client.post("/v1/models", data={"name": "my push takes", "n_states": "10"},
                               files={"file": ("../push takes.npz", f, "application/octet-stream")})
    assert response.status_code == 202, response.text
    model = wait_model(client, response.json()["id"])
    assert model["state"] == "ready", model["error"]
    assert model["name"] == "my push takes" and model["action"] == "push" and model["source"] == "upload"
    assert model["meta"]["takes"] == 2 and model["meta"]["n_states"] == 10 and model["meta"]["files"] == ["push takes.npz"]
    assert not list((server.data_dir / "uploads").iterdir()), "uploaded motion files are removed after training"
    job = wait_job(client, upload(client, media.clip, model=model["id"]).json()["id"])
    assert job["state"] == "done" and job["model"] == model["id"]
    assert client.delete(model["status_url"]).status_code == 204
    assert not (server.data_dir / "models" / f"{model['id']}.npz").exists()


def test_garbage_upload_fails_with_a_message(server, client, media):
    with open(media.garbage_npz, "rb") as f:
        response = client.post("/v1/models", files={"file": ("garbage.npz", f, "application/octet-stream")})
    assert response.status_code == 202
    model = wait_model(client, response.json()["id"])
    assert model["state"] == "failed"
    assert model["error"].startswith("garbage.npz: "), "the error names the client's file, not the server's path"
    assert str(server.data_dir) not in model["error"]
    refused = upload(client, media.clip, model=model["id"])
    assert refused.status_code == 409 and refused.json()["error"]["code"] == "model_not_ready"
    assert client.delete(model["status_url"]).status_code == 204
