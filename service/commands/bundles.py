"""The model a tracking command runs (``vfriend track``, ``run``, ``eval tracking``, ``calibrate``)."""

from __future__ import annotations

from pipeline.errors import InputError
from pipeline.models.bundle import ModelBundle
from pipeline.stream.stages import check_bundle


def load_pipeline_model(path: str) -> ModelBundle:
    """The bundle at ``path``, checked to be for the pipeline's canonical 14-vertex body; an
    :class:`InputError` naming the file otherwise."""
    bundle = ModelBundle.load(path)
    try:
        check_bundle(bundle)
    except InputError as exc:
        raise InputError(path, exc.problem) from None
    return bundle
