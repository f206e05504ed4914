"""`make eval-ood` (:mod:`anyact_training.eval.ood`): the protocol's constants, the HDM05 families, the
metrics and their aggregation."""
from __future__ import annotations

import numpy as np

from anyact_runtime.geometry.metrics import band_power_share, dominant_frequency
from anyact_runtime.geometry.views import JD_VIEWS, orthographic_view_project
from anyact_runtime.motion.features import FPS
from anyact_runtime.motion.skeleton import CUE_JOINT_INDICES, FOOT_JOINTS, JOINT_INDEX

NEUTRAL_PROMPT = "a person moves"
MAX_SECONDS = 10.0
RHYTHM_TOL = 0.10
MIN_RHYTHM_HZ = 0.3  # dominant_frequency's default lower bound: two periods must fit
TARGETS = {"hdm05_neutral": 0.7, "authored": 0.6, "rhythm": 0.7}

# HDM05 class -> (family key, descriptive prompt). Matched by prefix of the class name (the
# full names carry repetition counts, e.g. squat1Reps, hopBothLegs1hops).
HDM05_PROMPTS: dict[str, tuple[str, str]] = {
    "squat": ("squat", "a person does squats"),
    "hopBothLegs": ("hopBothLegs", "a person hops on both legs"),
    "depositFloor": ("depositFloorR", "a person bends down and puts something on the floor with the right hand"),
    "kickLFront": ("kickLFront", "a person kicks forward with the left leg"),
    "grabHigh": ("grabHighR", "a person reaches up high with the right hand"),
    "elbowToKnee": ("elbowToKnee", "a person touches the elbow to the opposite knee"),
    "lieDownFloor": ("lieDownFloor", "a person lies down on the floor"),
    "jogLeftCircle": ("jogLeftCircle", "a person jogs in a circle to the left"),
    "rotateArms": ("rotateArmsBackward", "a person circles the arms backward"),
    "sneak": ("sneak", "a person sneaks forward"),
    "throwBasketball": ("throwBasketball", "a person throws a basketball"),
}


def hdm05_family(cls: object) -> tuple[str, str]:
    """(family key, descriptive prompt) of an HDM05 class name; ValueError for an unknown class."""
    name = str(cls)
    for prefix, value in HDM05_PROMPTS.items():
        if name.startswith(prefix) or name == value[0]:
            return value
    raise ValueError(f"unknown HDM05 class {name!r}: eval_ood knows {sorted(HDM05_PROMPTS)} (prefixes)")

# ==============================================================================================
# Metrics and aggregation
# ==============================================================================================

def floor_penetration_cm(joints: np.ndarray) -> float:
    """Mean over frames of the depth below the floor (y = 0) of the lowest foot joint
    (Foot/Toes, left/right), in cm; 0 for a motion whose feet never go below the floor."""
    lowest = np.asarray(joints)[:, list(FOOT_JOINTS), 1].min(axis=1)
    return float(np.maximum(-lowest, 0.0).mean() * 100.0)


def _sparse_view_signal(joints: np.ndarray, view: int) -> np.ndarray:
    yaw, pitch = JD_VIEWS[view]
    proj = orthographic_view_project(joints[:, list(CUE_JOINT_INDICES)] - joints[:, [JOINT_INDEX["Hips"]]], yaw, pitch)
    return proj.reshape(len(joints), -1)


def generated_frequency(joints: np.ndarray, view: int) -> float:
    """Dominant frequency of the generated sparse joints (root-relative) seen in JD view
    ``view`` — eval_condition's rhythm computation."""
    return dominant_frequency(_sparse_view_signal(joints, view), FPS)


def generated_beat(joints: np.ndarray, view: int, known_hz: float) -> float:
    """How strongly the generated sparse joints (as in :func:`generated_frequency`) carry the cue's
    beat: the share of their power within RHYTHM_TOL of ``known_hz`` (``band_power_share``). A
    motion that moves at the beat but less than it moves slowly scores low even when its
    dominant frequency is missed only narrowly; compare with the cue's own share."""
    return band_power_share(_sparse_view_signal(joints, view), FPS, known_hz, RHYTHM_TOL)


def rhythm_hit(freq: float, known: float, tol: float = RHYTHM_TOL) -> bool:
    return bool(abs(freq - known) <= tol * known)


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 and np.isfinite(a) and np.isfinite(b) else float("nan")


def family_stats(records: list[dict]) -> dict:
    """Aggregate per-generation records of one family and prompt (each: ``jd_cue``, ``jd_text``,
    ``jitter_cue``, ``jitter_text``, ``fsr_cue``, ``fsr_text``, ``pen_cue``, ``pen_text``,
    ``rhythm_cue`` / ``rhythm_text`` = True / False / None (not periodic)). Means over all
    records (every case has the same number of seeds, so this is the mean over cases of the
    per-case seed means); ratios are cue mean / text-only mean."""
    if not records:
        raise ValueError("family_stats: no records")
    mean = {k: float(np.mean([r[k] for r in records]))
            for k in ("jd_cue", "jd_text", "jitter_cue", "jitter_text", "fsr_cue", "fsr_text", "pen_cue", "pen_text")}
    out = dict(mean, generations=len(records),
               jd_ratio=_ratio(mean["jd_cue"], mean["jd_text"]),
               r_jitter=_ratio(mean["jitter_cue"], mean["jitter_text"]),
               r_fsr=_ratio(mean["fsr_cue"], mean["fsr_text"]))
    for key in ("beat_cue", "beat_text", "beat_known"):  # periodic cases only (absent in older stores)
        vals = [r[key] for r in records if r.get(key) is not None]
        if vals:
            out[key] = float(np.mean(vals))
    for side in ("cue", "text"):
        hits = [r[f"rhythm_{side}"] for r in records if r.get(f"rhythm_{side}") is not None]
        out[f"rhythm_{side}_hits"] = int(sum(hits))
        out[f"rhythm_{side}_total"] = len(hits)
        out[f"rhythm_{side}_share"] = float(np.mean(hits)) if hits else float("nan")
    return out


def _median(values) -> float:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def summarize(families: list[dict]) -> dict:
    """The summary rows from the family rows (each with ``part``, ``prompt_kind`` and the
    :func:`family_stats` fields): median JD-Min ratio over the HDM05 families per prompt kind,
    the same over the authored families, and the authored rhythm share (hits / periodic
    generations, over both prompts, and per prompt)."""
    out: dict = {}
    for part in ("hdm05", "authored"):
        for kind in ("neutral", "descriptive"):
            rows = [f for f in families if f["part"] == part and f["prompt_kind"] == kind]
            out[f"{part}_{kind}_median_ratio"] = _median([f["jd_ratio"] for f in rows])
            out[f"{part}_{kind}_families"] = len(rows)
    for kinds, name in ((("neutral", "descriptive"), "authored_rhythm"), (("neutral",), "authored_rhythm_neutral"),
                        (("descriptive",), "authored_rhythm_descriptive")):
        rows = [f for f in families if f["part"] == "authored" and f["prompt_kind"] in kinds]
        hits = sum(f["rhythm_cue_hits"] for f in rows)
        total = sum(f["rhythm_cue_total"] for f in rows)
        out[f"{name}_hits"], out[f"{name}_total"] = hits, total
        out[f"{name}_share"] = hits / total if total else float("nan")
        t_hits = sum(f["rhythm_text_hits"] for f in rows)
        out[f"{name}_text_share"] = t_hits / total if total else float("nan")
    return out
