"""The service's routes, one :class:`fastapi.APIRouter` per area (``create_app`` includes them in this order,
which is the order of the paths in the OpenAPI document):

- :mod:`.health` — ``/healthz``, ``/readyz``, ``/metrics``
- :mod:`.models` — ``/v1/models…``
- :mod:`.jobs` — ``/v1/jobs…`` (upload, list, state, video, poses, delete)
- :mod:`.samples` — ``/v1/samples…``
- :mod:`.streams` — ``WS /v1/jobs/{job_id}/stream``
- :mod:`.live` — ``WS /v1/live``

:mod:`.deps` holds the dependencies the handlers take (store, jobs, registry, settings, live
stats), :mod:`.common` the error response tables and the conversions to response models.
"""
