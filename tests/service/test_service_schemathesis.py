"""The live server keeps to its OpenAPI document, ``openapi.yaml`` (property tests by schemathesis;
that the file is the served spec is ``test_service_openapi.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from needs import dev_module
from service_helpers import API_KEY

REPO = Path(__file__).resolve().parents[2]

# The test is generated from the spec when the module is collected, so the dev dependency is
# needed here: this module alone is skipped without it (a failure under VFRIEND_CI=1).
schemathesis = dev_module("schemathesis")
hypothesis = dev_module("hypothesis")

# The spec under test is openapi.yaml itself (equal to the served one: test_service_openapi.py); the cases run
# against the live server with auth on (so the checks that routes refuse requests without the key
# apply too). POST /v1/models is left out: it starts trainings (its JSON and
# multipart forms are tested in test_service_models). POST /v1/jobs stays: the generated uploads
# are refused early (unknown model, malformed fields, not a video).
schema = schemathesis.openapi.from_dict(yaml.safe_load((REPO / "openapi.yaml").read_text())).exclude(
    method="POST", path="/v1/models")


@pytest.mark.slow
@schema.parametrize()
@hypothesis.settings(max_examples=6, deadline=None, suppress_health_check=list(hypothesis.HealthCheck),
                     database=None, derandomize=True)
def test_server_keeps_to_its_spec(case, guarded):
    """No 500s, every status, content type and body one the spec declares, auth enforced where declared."""
    case.call_and_validate(base_url=guarded.url, headers={"Authorization": f"Bearer {API_KEY}"})
