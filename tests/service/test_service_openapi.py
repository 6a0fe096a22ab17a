"""The OpenAPI document: ``openapi.yaml`` is what the app serves (the live server keeps to it:
``test_service_schemathesis.py``)."""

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
