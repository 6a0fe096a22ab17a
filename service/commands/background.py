"""``vfriend eval background``: print the background-subtraction report
(:mod:`pipeline.evaluation.background`) for every sequence whose data is at hand."""

from __future__ import annotations

import json
import os
from pathlib import Path

from pipeline.evaluation.background import evaluate, real_video_report, rendered_shadows_sequence, wallflower_sequence

#: The real data folder: $VFRIEND_SHARED_DATA, else ../shared/data beside the checkout.
SHARED_DATA = Path(os.environ.get("VFRIEND_SHARED_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"))


def eval_background(args) -> int:
    """Print the JSON report of every method on every sequence whose data is available."""
    results, parameters, skipped = {}, {}, {}
    wallflower = SHARED_DATA / "video" / "wallflower-camouflage"
    makers = [("rendered_shadows", rendered_shadows_sequence)]
    if wallflower.is_dir():
        makers.append(("wallflower_camouflage", lambda: wallflower_sequence(wallflower)))
    else:
        skipped["wallflower_camouflage"] = f"data folder {wallflower} not found (set VFRIEND_SHARED_DATA)"
    for name, make in makers:
        sequence = make()
        results[name] = evaluate(sequence)
        parameters[name] = sequence.parameters
    report = {"sequences": results, "parameters": parameters}
    real = SHARED_DATA / "video" / "one-by-one-person-detection.mp4"
    if real.is_file():
        scores, real_parameters = real_video_report(real)
        report["real_video"] = {"one_by_one": scores, "parameters": real_parameters}
    else:
        skipped["one_by_one"] = f"video {real} not found (set VFRIEND_SHARED_DATA)"
    if skipped:
        report["skipped"] = skipped
    print(json.dumps(report, indent=2))
    return 0
