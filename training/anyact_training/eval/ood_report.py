"""`make eval-ood` (:mod:`anyact_training.eval.ood`): the results store and its markdown report."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .ood_protocol import TARGETS

# ==============================================================================================
# Output
# ==============================================================================================

def _f(x, fmt="{:.3f}") -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "n/a"
    return fmt.format(x)


def _share(hits, total) -> str:
    return f"{hits / total:.2f} ({hits}/{total})" if total else "-"


def _verdict(value: float, target: float, le: bool) -> str:
    if value is None or not np.isfinite(value):
        return "not run"
    ok = value <= target if le else value >= target
    return "met" if ok else "missed"


def render_markdown(store: dict) -> str:
    runs = store["runs"]
    labels = list(runs)
    lines = ["# Motion condition learning — out-of-distribution cues (issue 10 §4)", "",
             "Written by `python -m anyact_training.eval.ood` (`make eval-ood`); one column per stored run "
             "(label), earlier runs kept beside later ones; the protocol is in the module docstring of "
             "`training/anyact_training/eval/ood.py`. JD-Min ratio = mean JD-Min with the cue / mean JD-Min "
             "of the text-only base with the same prompt, length and seeds (lower is better); rhythm = share "
             "of generations of periodic authored cases whose dominant frequency is within 10% of the known "
             "one; beat share = share of the generated sparse joints' power (0.3-5 Hz) within 10% of the known "
             "frequency, beside the cue's own (a motion that moves mostly slower than the cue scores low); "
             "R-Jitter / R-FSR = cue / text-only; penetration = mean depth of the lowest foot joint "
             "below the floor (cm).", "",
             "HDM05 (evaluation only): M. Müller, T. Röder, M. Clausen, B. Eberhardt, B. Krüger, A. Weber, "
             "\"Documentation Mocap Database HDM05\", CG-2007-2, Universität Bonn, 2007 (CC BY-SA 3.0); the "
             "cut actions of zhangchi8620/JointLearning-HDM05. No HDM05 data or motion is stored here, only "
             "these numbers.", "", "## Summary", "",
             "| | target | " + " | ".join(f"`{lab}`" for lab in labels) + " |",
             "|---|---|" + "---|" * len(labels)]

    def row(name, target, cells):
        lines.append(f"| {name} | {target} | " + " | ".join(cells) + " |")

    def s(lab):
        return runs[lab]["summary"]

    def ratio_cell(lab, key, target=None):
        v = s(lab).get(key, float("nan"))
        if not np.isfinite(v):
            return "not run"
        n = s(lab).get(key.replace("median_ratio", "families"), 0)
        tail = f" {_verdict(v, target, True)}" if target is not None else ""
        return f"{v:.3f} ({n} families){tail}"

    row("HDM05: median JD-Min ratio, neutral prompt", f"<= {TARGETS['hdm05_neutral']}",
        [ratio_cell(lab, "hdm05_neutral_median_ratio", TARGETS["hdm05_neutral"]) for lab in labels])
    row("HDM05: median JD-Min ratio, descriptive prompt", "report",
        [ratio_cell(lab, "hdm05_descriptive_median_ratio") for lab in labels])
    row("authored: median JD-Min ratio, neutral prompt", f"<= {TARGETS['authored']}",
        [ratio_cell(lab, "authored_neutral_median_ratio", TARGETS["authored"]) for lab in labels])
    row("authored: median JD-Min ratio, descriptive prompt", "report",
        [ratio_cell(lab, "authored_descriptive_median_ratio") for lab in labels])

    def rhythm_cell(lab, name, target=None):
        su = s(lab)
        total = su.get(f"{name}_total", 0)
        if not total:
            return "not run"
        v = su[f"{name}_share"]
        tail = f" {_verdict(v, target, False)}" if target is not None else ""
        return f"{_share(su[f'{name}_hits'], total)}{tail}; text-only {su[f'{name}_text_share']:.2f}"

    row("authored: rhythm within 10%, both prompts", f">= {TARGETS['rhythm']:.0%}",
        [rhythm_cell(lab, "authored_rhythm", TARGETS["rhythm"]) for lab in labels])
    row("authored: rhythm within 10%, neutral / descriptive", "report",
        [(rhythm_cell(lab, "authored_rhythm_neutral").split(";")[0] + " / "
          + rhythm_cell(lab, "authored_rhythm_descriptive").split(";")[0]) for lab in labels])

    def loco_cell(lab):
        lo = runs[lab].get("loco", {})
        if lo.get("status") != "run":
            return "not run"
        r = lo["rows"]
        a = r["leave-content-out graph"]["neutral"]["jd_ratio"]
        b = r["shipped graph (saw the content)"]["neutral"]["jd_ratio"]
        return f"{a:.3f} (shipped {b:.3f})"

    row("leave-content-out: JD-Min ratio, neutral prompt", "report", [loco_cell(lab) for lab in labels])
    row("cue graph", "", [f"`{runs[lab]['graph']}`" for lab in labels])
    row("options", "", [", ".join([f"{k}={v}" for k, v in runs[lab]["options"].items()]
                                  + [f"{k}={runs[lab][k]:g}" for k in ("refine", "cleanup") if runs[lab].get(k)])
                        or "defaults" for lab in labels])
    def time_cell(run):
        cpu = run.get("cpu_s")
        cpu_s = f", CPU {cpu / 60:.1f} min" if cpu is not None and np.isfinite(cpu) else ""
        return (f"{run['wall_s'] / 60:.1f} min wall{cpu_s} ({run['timing']['cue_calls']} cue + "
                f"{run['timing']['text_calls']} text generations, {run['threads']} thread(s))")

    row("run time (2 cores; wall time grows with other load)", "<= ~15 min", [time_cell(runs[lab]) for lab in labels])

    for lab in labels:
        run = runs[lab]
        lines += ["", f"## `{lab}`", "", f"Command: `{run['command']}` ({run['date']}).", ""]
        if run.get("notes"):
            lines += [f"* {n}" for n in run["notes"]] + [""]
        fams = run["families"]
        if fams:
            lines += ["| part | family | prompt | cases | gens | JD-Min cue | JD-Min text | ratio | R-Jitter | R-FSR | "
                      "penetration cue / text (cm) | rhythm cue | rhythm text | known Hz | beat share cue / text (cue's own) |",
                      "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
            for f in fams:
                hz = f.get("known_hz")
                hz_s = "-" if not hz else (f"{hz[0]:.2f}" if abs(hz[1] - hz[0]) < 1e-9 else f"{hz[0]:.2f}-{hz[1]:.2f}")
                lines.append(
                    f"| {f['part']} | {f['family']} | {f['prompt_kind']}: \"{f['prompt']}\" | {f['cases']} | "
                    f"{f['generations']} | "
                    f"{f['jd_cue']:.4f} | {f['jd_text']:.4f} | {_f(f['jd_ratio'])} | {_f(f['r_jitter'])} | "
                    f"{_f(f['r_fsr'])} | {f['pen_cue']:.2f} / {f['pen_text']:.2f} | "
                    f"{_share(f['rhythm_cue_hits'], f['rhythm_cue_total'])} | "
                    f"{_share(f['rhythm_text_hits'], f['rhythm_text_total'])} | {hz_s} | {_beat(f)} |")
        for part, reason in run.get("not_run", {}).items():
            lines.append(f"\n{part}: not run — {reason}")
        lo = run.get("loco", {})
        lines += ["", "### Leave-content-out", ""]
        if lo.get("status") != "run":
            lines.append(f"Not run: {lo.get('reason', 'no --graph-loco given')}.")
        else:
            lines += [f"Content group `{lo['content']}*` ({', '.join(lo['contents'])}), {lo['takes']} Bandai test takes, "
                      f"one seeded camera each (augmentation off); graph `{lo['graph']}`.", "",
                      "| method | prompt | gens | JD-Min cue | JD-Min text | ratio | R-Jitter | R-FSR | "
                      "rhythm cue (cue's own Hz) |",
                      "|---|---|---|---|---|---|---|---|---|"]
            for method, kinds in lo["rows"].items():
                for kind, f in kinds.items():
                    lines.append(f"| {method} | {kind} | {f['generations']} | {f['jd_cue']:.4f} | {f['jd_text']:.4f} | "
                                 f"{_f(f['jd_ratio'])} | {_f(f['r_jitter'])} | {_f(f['r_fsr'])} | "
                                 f"{_share(f['rhythm_cue_hits'], f['rhythm_cue_total'])} |")
    return "\n".join(lines) + "\n"


def _beat(f: dict) -> str:
    """The family's beat shares (``ood_protocol.generated_beat``); '-' where not periodic or not
    measured (columns stored before session 9)."""
    if "beat_cue" not in f:
        return "-"
    return f"{f['beat_cue']:.2f} / {f['beat_text']:.2f} ({f['beat_known']:.2f})"


def clean(obj):
    """JSON-safe: NaN -> None, numpy scalars -> Python, floats to 6 significant digits."""
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(f"{float(obj):.6g}")
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def unclean(obj):
    """Back from JSON: None in numeric summary slots -> NaN (for rendering)."""
    if isinstance(obj, dict):
        return {k: (float("nan") if v is None and k not in ("known_hz", "onset_s", "reason") else unclean(v))
                for k, v in obj.items()}
    if isinstance(obj, list):
        return [unclean(v) for v in obj]
    return obj


def load_store(path: Path) -> dict:
    if not path.exists():
        return {"runs": {}}
    try:
        store = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path} exists but is not readable JSON ({e}); move it away to start afresh") from None
    if not isinstance(store, dict) or not isinstance(store.get("runs"), dict):
        raise ValueError(f"{path} exists but is not an eval_ood results file (no 'runs' object)")
    return store
