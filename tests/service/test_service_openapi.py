"""The OpenAPI document: ``openapi.yaml`` is what the app serves, and the live server keeps to it (schemathesis)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]


def test_openapi_yaml_is_the_served_spec():
    from service.app import create_app, openapi_yaml
    from service.settings import Settings

    on_disk = yaml.safe_load((REPO / "openapi.yaml").read_text())
    served = create_app(Settings(data_dir=Path("unused"))).openapi()
    assert on_disk == yaml.safe_load(openapi_yaml()) == _plain(served), "openapi.yaml is stale: run `make openapi`"


def _plain(value):
    import json

    return json.loads(json.dumps(value))


@pytest.mark.slow
def test_served_spec_matches_the_file(client):
    assert client.get("/openapi.json").json() == yaml.safe_load((REPO / "openapi.yaml").read_text())


schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from service_helpers import API_KEY  # noqa: E402

# The spec under test is openapi.yaml itself (equal to the served one, above); the cases run
# against the live server with auth on (so the checks that routes refuse requests without the key
# apply too). POST /v1/models is left out: it starts trainings (its JSON and
# multipart forms are tested in test_service_models). POST /v1/jobs stays: the generated uploads
# are refused early (unknown model, malformed fields, not a video).
schema = schemathesis.openapi.from_dict(yaml.safe_load((REPO / "openapi.yaml").read_text())).exclude(
    method="POST", path="/v1/models")


@pytest.mark.slow
@schema.parametrize()
@settings(max_examples=6, deadline=None, suppress_health_check=list(HealthCheck), database=None, derandomize=True)
def test_server_keeps_to_its_spec(case, guarded):
    """No 500s, every status, content type and body one the spec declares, auth enforced where declared."""
    case.call_and_validate(base_url=guarded.url, headers={"Authorization": f"Bearer {API_KEY}"})
