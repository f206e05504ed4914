"""`make eval-ood` (:mod:`anyact_training.eval.ood`): generation through the runtime and the three parts
(HDM05, authored, leave-content-out)."""
from __future__ import annotations

import contextlib
import dataclasses
import inspect
import json
import time
from pathlib import Path

import numpy as np

from anyact_runtime import sessions
from anyact_runtime.cue.cue import Cue, normalized
from anyact_runtime.cue.layout import whole_tokens
from anyact_runtime.errors import AnyActError
from anyact_runtime.geometry.metrics import band_power_share, compute_metrics, dominant_frequency
from anyact_runtime.geometry.projection import AugmentParams, project_cue
from anyact_runtime.motion.features import FPS, features_to_motion

from .ood_cases import AUTHORED, authored_cases
from .ood_protocol import (
    HDM05_PROMPTS,
    MAX_SECONDS,
    MIN_RHYTHM_HZ,
    NEUTRAL_PROMPT,
    RHYTHM_TOL,
    family_stats,
    floor_penetration_cm,
    generated_beat,
    generated_frequency,
    hdm05_family,
    rhythm_hit,
)

# ==============================================================================================
# Generation
# ==============================================================================================

def runtime_supports_candidates() -> bool:
    """Whether this runtime's generate() takes ``candidates=`` (best-of-K): generate() passes its
    keyword options (``inspect.signature``: ``**sample_options``) to ``SampleOptions``, which
    ``BaseGenerator.generate`` (what this benchmark calls) takes, so the option exists iff it is
    an explicit parameter of both or a ``SampleOptions`` field."""
    from anyact_runtime.generation import generator
    params = inspect.signature(generator.generate).parameters
    forwards = "candidates" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    return forwards and "candidates" in {f.name for f in dataclasses.fields(generator.SampleOptions)}


def check_cue_graph(path: Path) -> Path:
    """The ONNX file of a cue graph (a file, or a folder holding mask_transformer_cue.onnx);
    ValueError naming the problem."""
    path = Path(path)
    if path.is_dir():
        path = path / "mask_transformer_cue.onnx"
    if not path.is_file():
        raise ValueError(f"cue graph not found: {path} (give the .onnx file or its folder)")
    s = sessions.session(path)
    names = {i.name for i in s.get_inputs()}
    need = {"tokens", "text", "drop", "lengths", "cue", "cue_drop"}
    if not need <= names:
        raise ValueError(f"{path} is not a cue graph: inputs {sorted(names)}, needs {sorted(need)}")
    return path


class Generator:
    """The runtime's generator (``BaseGenerator.generate``: the numpy loop over the ONNX graphs,
    best-of-K included when ``candidates`` is among the options), one instance per cue graph
    (sessions are shared process-wide); text-only motions cached by (prompt, frames, seed)."""

    def __init__(self, options: dict, refine: float = 0.0, cleanup: float = 0.0):
        self.options = options
        self.refine = refine  # cue-fit refinement strength (anyact_runtime.generation.refine; 0: off)
        self.cleanup = cleanup  # clean-up filter sigma, on cue and text motions alike (generation.cleanup; 0: off)
        self._gens: dict = {}
        self._text_cache: dict = {}
        self.timing = {"cue_calls": 0, "cue_s": 0.0, "cue_frames": 0, "text_calls": 0, "text_s": 0.0}
        self.current: Path | None = None

    def _generator(self, path: Path | None):
        from anyact_runtime.generation.generator import BaseGenerator
        key = None if path is None else str(Path(path).resolve())
        if key not in self._gens:
            if path is None:
                g = BaseGenerator()
            elif Path(path).name == "mask_transformer_cue.onnx":
                g = BaseGenerator(cue_model_dir=Path(path).parent)
            else:  # a differently named graph file: this instance's cue session only
                g = BaseGenerator()
                g.cue = sessions.session(path)
            self._gens[key] = g
        return self._gens[key]

    @contextlib.contextmanager
    def graph(self, path: Path | None):
        """Cue-guided calls inside use the cue graph ``path`` (None: the shipped one)."""
        old, self.current = self.current, path
        try:
            yield
        finally:
            self.current = old

    def text(self, prompt: str, frames: int, seed: int) -> np.ndarray:
        from anyact_runtime.generation.generator import SampleOptions
        key = (prompt, frames, seed)
        if key not in self._text_cache:
            t0 = time.perf_counter()
            m = self._clean(self._generator(None).generate(prompt, frames / FPS, seed, SampleOptions()))
            self.timing["text_s"] += time.perf_counter() - t0
            self.timing["text_calls"] += 1
            self._text_cache[key] = m.joints()
        return self._text_cache[key]

    def _clean(self, m):
        if not self.cleanup:
            return m
        from anyact_runtime.generation.cleanup import clean_motion
        return clean_motion(m, self.cleanup)[0]

    def cue(self, prompt: str, cue: Cue, seed: int) -> np.ndarray:
        from anyact_runtime.generation.generator import SampleOptions
        t0 = time.perf_counter()
        m = self._generator(self.current).generate(prompt, None, seed, SampleOptions(**self.options), cue=cue)
        if self.refine:
            from anyact_runtime.generation.refine import refine_to_cue
            cj, cm = normalized(cue)
            m = refine_to_cue(m, cj[:m.num_frames], cm[:m.num_frames], self.refine)[0]
        m = self._clean(m)
        self.timing["cue_s"] += time.perf_counter() - t0
        self.timing["cue_calls"] += 1
        self.timing["cue_frames"] += m.num_frames
        return m.joints()


def evaluate_cue(gen: Generator, cue: Cue, prompt: str, seeds: list[int], known_hz: float | None) -> list[dict]:
    """Per seed: the cue-guided and the text-only motion (same prompt, same length, same seed)
    against the cue; one record per seed (see :func:`family_stats`)."""
    cj, cm = normalized(cue)
    frames = whole_tokens(len(cj))  # the generator crops the cue to whole tokens
    cj, cm = cj[:frames], cm[:frames]
    periodic = known_hz is not None and frames >= 2 * FPS / MIN_RHYTHM_HZ
    # the cue's own beat strength (its 2D tracks), beside the generated motions' (generated_beat)
    beat_known = band_power_share(cj.reshape(frames, -1), FPS, known_hz, RHYTHM_TOL) if periodic else None
    out = []
    for seed in seeds:
        rec = {"seed": seed, **({"beat_known": beat_known} if periodic else {})}
        for side, joints in (("cue", gen.cue(prompt, cue, seed)), ("text", gen.text(prompt, frames, seed))):
            if len(joints) != frames:
                raise RuntimeError(f"{side} motion has {len(joints)} frames, the cue {frames}")
            met = compute_metrics(joints, FPS, cj, cm)
            rec[f"jd_{side}"] = met["jd_min"]
            rec[f"jitter_{side}"] = met["jitter"]
            rec[f"fsr_{side}"] = met["fsr"]
            rec[f"pen_{side}"] = floor_penetration_cm(joints)
            if periodic:
                hz = generated_frequency(joints, met["jd_min_view"])
                rec[f"hz_{side}"] = hz
                rec[f"rhythm_{side}"] = rhythm_hit(hz, known_hz)
                rec[f"beat_{side}"] = generated_beat(joints, met["jd_min_view"], known_hz)
            else:
                rec[f"rhythm_{side}"] = None
        out.append(rec)
    return out


# ==============================================================================================
# The three parts
# ==============================================================================================

def select_takes(takes: list[dict], n: int, rng: np.random.Generator) -> list[dict]:
    """Up to ``n`` takes, spread over the actors: actors in a seeded order, each actor's takes
    shuffled, then one take per actor in turn."""
    by_actor: dict[str, list[dict]] = {}
    for t in sorted(takes, key=lambda t: str(t["name"])):
        by_actor.setdefault(str(t["actor"]), []).append(t)
    actors = sorted(by_actor)
    actors = [actors[i] for i in rng.permutation(len(actors))]
    queues = [[by_actor[a][i] for i in rng.permutation(len(by_actor[a]))] for a in actors]
    picked = []
    while len(picked) < n and any(queues):
        for q in queues:
            if q and len(picked) < n:
                picked.append(q.pop(0))
    return picked


def load_hdm05_takes(root: Path) -> list[dict]:
    try:
        from ..data.ood_data import load_hdm05
    except ImportError as e:
        raise ValueError(f"the HDM05 reader anyact_training.data.ood_data.load_hdm05 is not available ({e}); "
                         f"skip this part with --parts authored") from None
    if not Path(root).exists():
        raise ValueError(f"HDM05 data not found at {root}: run `make ood-data` (or skip it with --parts authored)")
    try:
        return load_hdm05(root)
    except AnyActError as e:
        raise ValueError(f"{e} (or skip HDM05 with --parts authored)") from None


def run_hdm05(gen: Generator, takes: list[dict], args, log) -> tuple[list[dict], list[dict], list[str]]:
    by_family: dict[str, list[dict]] = {}
    prompts: dict[str, str] = {}
    for t in takes:
        fam, prompt = hdm05_family(t["cls"])
        by_family.setdefault(fam, []).append(t)
        prompts[fam] = prompt
    order = [v[0] for v in HDM05_PROMPTS.values() if v[0] in by_family]
    notes = []
    if args.families:
        absent = [f for f in args.families if f not in AUTHORED and f not in by_family]
        if absent:
            notes.append(f"HDM05 families asked for but absent from the data: {', '.join(absent)}")
            log(notes[-1])
        order = [f for f in order if f in args.families]
    families, cases = [], []
    for fi, fam in enumerate(order):
        picked = select_takes(by_family[fam], args.takes, np.random.default_rng([args.seed, 1, fi]))
        records = {"neutral": [], "descriptive": []}
        for ti, take in enumerate(picked):
            motion = take["motion"]
            if abs(motion.fps - FPS) > 1e-6:
                motion = motion.resample(FPS)
            joints = motion.joints()[: int(MAX_SECONDS * FPS)]
            joints = joints[: whole_tokens(len(joints))]
            if len(joints) < 8:
                log(f"  skip {take['name']}: {len(joints)} frames")
                continue
            for cam in range(args.cameras):
                cue = project_cue(joints, FPS, np.random.default_rng([args.seed, 1, fi, ti, cam]),
                                  augment=AugmentParams.none())
                for kind, prompt in (("neutral", NEUTRAL_PROMPT), ("descriptive", prompts[fam])):
                    recs = evaluate_cue(gen, cue, prompt, args.seed_list, None)
                    records[kind] += recs
                    cases.append({"part": "hdm05", "family": fam, "take": str(take["name"]), "actor": str(take["actor"]),
                                  "camera": cam, "prompt_kind": kind, "frames": len(joints), "records": recs})
        for kind, prompt in (("neutral", NEUTRAL_PROMPT), ("descriptive", prompts[fam])):
            if records[kind]:
                families.append(dict(family_stats(records[kind]), part="hdm05", family=fam, prompt_kind=kind,
                                     prompt=prompt, takes=len(picked), cases=len(records[kind]) // len(args.seed_list)))
        log(f"hdm05 {fam}: {len(picked)} takes x {args.cameras} cameras done")
    return families, cases, notes


def run_authored(gen: Generator, args, log) -> tuple[list[dict], list[dict]]:
    fams = [f for f in AUTHORED if not args.families or f in args.families]
    all_cases = authored_cases(fams, args.views, args.proportions, args.authored_seconds, args.seed)
    families, cases = [], []
    for fam in fams:
        records = {"neutral": [], "descriptive": []}
        mine = [c for c in all_cases if c["family"] == fam]
        for c in mine:
            for kind, prompt in (("neutral", NEUTRAL_PROMPT), ("descriptive", AUTHORED[fam].prompt)):
                recs = evaluate_cue(gen, c["cue"], prompt, args.seed_list, c["known_hz"])
                records[kind] += recs
                cases.append({"part": "authored", "family": fam, "case": c["name"], "view": c["view"],
                              "proportions": c["proportions"], "known_hz": c["known_hz"], "onset_s": c["onset_s"],
                              "prompt_kind": kind, "frames": c["cue"].num_frames, "records": recs})
        for kind, prompt in (("neutral", NEUTRAL_PROMPT), ("descriptive", AUTHORED[fam].prompt)):
            hz = [c["known_hz"] for c in mine if c["known_hz"] is not None]
            families.append(dict(family_stats(records[kind]), part="authored", family=fam, prompt_kind=kind, prompt=prompt,
                                 cases=len(mine), known_hz=[min(hz), max(hz)] if hz else None))
        log(f"authored {fam}: {len(mine)} cases done")
    return families, cases


def run_loco(gen: Generator, args, log) -> dict:
    """Leave-content-out: the loco graph and the shipped graph on cues of the Bandai test takes of
    one content group (content name starting with ``--loco-content``), with the take's first
    caption and the neutral prompt."""
    manifest_path = args.data / "manifest.json"
    if not manifest_path.is_file():
        raise ValueError(f"{manifest_path} missing: run `make data` (needed by --graph-loco)")
    manifest = json.loads(manifest_path.read_text())
    d = np.load(args.data / "test.npz")
    index = {str(n): i for i, n in enumerate(d["names"])}
    group = [t for t in manifest["takes"] if t["split"] == "test" and t["content"].startswith(args.loco_content)
             and t["file"] in index]
    if not group:
        contents = sorted({t["content"] for t in manifest["takes"] if t["split"] == "test"})
        raise ValueError(f"no test take of content {args.loco_content!r}*; test contents: {contents}")
    rng = np.random.default_rng([args.seed, 2])
    picked = [group[i] for i in sorted(rng.permutation(len(group))[: args.loco_takes])]
    contents = sorted({t["content"] for t in picked})
    rows: dict[str, dict] = {}
    for method, path in (("shipped graph (saw the content)", None), ("leave-content-out graph", args.graph_loco)):
        records = {"caption": [], "neutral": []}
        with gen.graph(path):
            for k, take in enumerate(picked):
                i = index[take["file"]]
                feats = d["features"][d["starts"][i]: d["starts"][i] + d["lengths"][i]]
                joints = features_to_motion(feats).joints()[: int(MAX_SECONDS * FPS)]
                joints = joints[: whole_tokens(len(joints))]
                cue = project_cue(joints, FPS, np.random.default_rng([args.seed, 2, k]), augment=AugmentParams.none())
                cj, cm = normalized(cue)
                frames = whole_tokens(len(cj))
                known = None
                if frames >= 2 * FPS / MIN_RHYTHM_HZ:  # periodic content: the cue's own frequency
                    known = dominant_frequency(cj[:frames].reshape(frames, -1), FPS)
                for kind, prompt in (("caption", take["captions"][0]), ("neutral", NEUTRAL_PROMPT)):
                    records[kind] += evaluate_cue(gen, cue, prompt, args.seed_list, known)
        rows[method] = {kind: family_stats(r) for kind, r in records.items()}
        log(f"loco {method}: done")
    return {"status": "run", "content": args.loco_content, "contents": contents, "takes": len(picked),
            "graph": str(args.graph_loco), "rows": rows}
