"""``vfriend data synth | inspect | sheet``: make, describe and draw motion data."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

from pipeline import skeleton
from pipeline.errors import InputError
from pipeline.evaluation.metrics import bone_length_cv
from pipeline.evaluation.sheet import contact_sheet
from pipeline.mocap.bvh import CMU_LABELS, CMU_TO_CANONICAL
from pipeline.mocap.native import save_interactions
from pipeline.mocap.sources import load_clips
from pipeline.mocap.synth import synthesize
from pipeline.motion import Interaction, Motion

#: Most clips drawn on one contact sheet (one row each).
MAX_SHEET_ROWS = 16


def synth(args) -> int:
    """Synthesise ``--takes`` takes of ``--action`` and save them as one .npz interaction file."""
    takes = synthesize(args.action, takes=args.takes, seed=args.seed, frames=args.frames)
    save_interactions(args.out, takes)
    frames = sorted({t.frames for t in takes})
    print(f"wrote {len(takes)} {args.action} takes ({'/'.join(map(str, frames))} frames, "
          f"{len(takes[0].joints)} joints, {takes[0].fps:g} fps, seed {args.seed}) to {args.out}")
    return 0


def describe(clip: Motion | Interaction) -> dict:
    """The JSON description of one clip printed by ``vfriend data inspect``."""
    people = [clip.a, clip.b] if isinstance(clip, Interaction) else [clip]
    joints = clip.joints
    edges = skeleton.edges_for(joints)
    if "left_hip" in joints and "right_hip" in joints:
        pelvis = [0.5 * (p.joint("left_hip")[:, 1] + p.joint("right_hip")[:, 1]) for p in people]
        hip_height = float(np.mean(np.concatenate(pelvis)))
    else:
        hip_height = None
    entry = {
        "name": clip.name,
        "label": clip.label if isinstance(clip, Interaction) else _bvh_label(clip),
        "frames": clip.frames,
        "fps": clip.fps,
        "joints": list(joints),
        "people": len(people),
        "duration_s": round(clip.frames / clip.fps, 4),
        "bone_length_cv": max(bone_length_cv(p.positions, edges) for p in people),
        "hip_height_m": hip_height,
    }
    if _is_bvh(clip):
        entry["joint_map"] = {name: CMU_TO_CANONICAL[name] for name in joints}
    return entry


def _is_bvh(clip: Motion | Interaction) -> bool:
    # Single-person clips come only from BVH files; pairs say so in their meta.
    return (isinstance(clip, Motion) or clip.meta.get("format") == "bvh") and tuple(clip.joints) == skeleton.JOINTS


def _bvh_label(motion: Motion) -> str | None:
    return CMU_LABELS.get(motion.name)


def inspect(args) -> int:
    """Print one JSON object ``{"clips": [...]}`` describing the data at ``args.path``."""
    clips = load_clips(args.path)
    json.dump({"clips": [describe(c) for c in clips]}, sys.stdout)
    sys.stdout.write("\n")
    return 0


def sheet(args) -> int:
    """Draw a contact sheet (8 instants per clip, one row per clip) to the PNG ``args.out``."""
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise InputError(out, "the contact sheet is written as PNG: give a .png file name")
    if not out.parent.is_dir():
        raise InputError(out, f"folder {out.parent} does not exist")
    clips = load_clips(args.path)
    drawn = clips[:MAX_SHEET_ROWS]
    image = contact_sheet(drawn)
    if not cv2.imwrite(str(out), image):
        raise InputError(out, "could not write the PNG")
    more = f" (the first {len(drawn)} of {len(clips)} clips)" if len(drawn) < len(clips) else ""
    print(f"wrote {out}: {image.shape[1]}x{image.shape[0]} contact sheet{more}")
    return 0
