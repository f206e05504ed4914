"""`make eval-ood` (training/anyact_training/eval/ood.py): the authored cues, the aggregation,
an end-to-end --quick run that keeps an earlier label, the HDM05 part against a fake reader,
and clear errors for bad arguments."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from anyact_runtime import sessions
from anyact_runtime.cue.cue import normalized
from anyact_runtime.geometry.metrics import dominant_frequency
from anyact_runtime.motion.skeleton import JOINT_INDEX
from anyact_training.eval import ood as E
from anyact_training.eval import ood_cases as C
from anyact_training.eval import ood_protocol as P
from anyact_training.eval import ood_runs as R

pytestmark = pytest.mark.torch


@pytest.fixture(autouse=True)
def _one_thread(monkeypatch):
    # eval_ood sets the runtime's session thread count from ANYACT_THREADS; restore it afterwards
    monkeypatch.setattr(sessions, "INTRA_OP_THREADS", sessions.INTRA_OP_THREADS)
    monkeypatch.setenv("ANYACT_THREADS", "1")


# ---- authored cues ---------------------------------------------------------------------------

PERIODIC = [f for f, fam in C.AUTHORED.items() if fam.freq_hz is not None]


@pytest.mark.parametrize("family", PERIODIC)
def test_authored_cues_have_their_known_frequency(family):
    cases = C.authored_cases([family], list(C.VIEWS), list(C.PROPORTIONS), 8.0, seed=0)
    assert len(cases) == len(C.VIEWS) * len(C.PROPORTIONS)
    lo, hi = C.AUTHORED[family].freq_hz
    for c in cases:
        assert lo <= c["known_hz"] <= hi
        cj, cm = normalized(c["cue"])
        assert cm.all(), f"{c['name']}: every joint in view"
        measured = dominant_frequency(cj.reshape(len(cj), -1), 20.0)
        # the spectrum's bin is 20/1024 Hz; allow two bins
        assert abs(measured - c["known_hz"]) <= 2 * 20 / 1024, (c["name"], measured, c["known_hz"])


def test_authored_frequencies_vary_with_the_seed_and_are_reproducible():
    a = C.authored_cases(["hops"], ["side"], ["human"], 8.0, seed=0)[0]
    b = C.authored_cases(["hops"], ["side"], ["human"], 8.0, seed=0)[0]
    c = C.authored_cases(["hops"], ["side"], ["human"], 8.0, seed=1)[0]
    assert a["known_hz"] == b["known_hz"] != c["known_hz"]
    np.testing.assert_array_equal(a["cue"].joints, b["cue"].joints)


def test_head_bob_moves_only_the_head_and_sit_down_lowers_once():
    t = np.arange(160) / 20.0
    j = C.author_head_bob(t, 2.0, C.PROPORTIONS["human"])
    moving = np.ptp(j, axis=0).max(axis=1) > 1e-9
    assert moving[JOINT_INDEX["Head"]] and moving.sum() == 1
    j = C.author_sit_down(t, 2.0, C.PROPORTIONS["human"])
    hips = j[:, JOINT_INDEX["Hips"], 1]
    assert np.all(np.diff(hips) <= 1e-12)  # never rises
    assert hips[0] - hips[-1] > 0.3 and np.ptp(hips[t >= 3.3]) < 1e-9  # down, then stays
    assert C.AUTHORED["sit-down"].freq_hz is None


def test_views_and_proportions_change_the_cue():
    side, front = (C.authored_case("arm-flaps", v, "human", 8.0, np.random.default_rng(0))["cue"] for v in ("side", "front"))
    # arms flap in the frontal plane: wide from the front, narrow from the side
    width = lambda cue: np.ptp(normalized(cue)[0][:, [3, 5], 0])  # noqa: E731
    assert width(front) > 3 * width(side)
    short = C.authored_case("gallop", "side", "short-forelimbs", 8.0, np.random.default_rng(0))["joints"]
    human = C.authored_case("gallop", "side", "human", 8.0, np.random.default_rng(0))["joints"]
    arm = lambda j: np.linalg.norm(j[:, JOINT_INDEX["Hand_L"]] - j[:, JOINT_INDEX["UpperArm_L"]], axis=-1).max()  # noqa: E731
    assert arm(short) < 0.6 * arm(human)
    # every figure is left-right consistent: left limbs and their bases on the +x side
    for fam in C.AUTHORED:
        j = C.authored_case(fam, "side", "human", 8.0, np.random.default_rng(0))["joints"]
        for name in ("UpperArm_L", "LowerArm_L", "Hand_L", "UpperLeg_L", "LowerLeg_L", "Foot_L"):
            assert (j[:, JOINT_INDEX[name], 0] > 0).all(), (fam, name)
            assert (j[:, JOINT_INDEX[name.replace("_L", "_R")], 0] < 0).all(), (fam, name)


def test_floor_penetration_and_generated_frequency():
    j = np.zeros((40, 22, 3))
    j[:, :, 1] = 0.5
    j[:20, JOINT_INDEX["Toes_L"], 1] = -0.02  # 2 cm deep for half the frames
    assert P.floor_penetration_cm(j) == pytest.approx(1.0)
    t = np.arange(160) / 20.0
    j = C.author_flaps(t, 1.5, C.PROPORTIONS["human"])
    assert abs(P.generated_frequency(j, 0) - 1.5) <= 0.04
    # the flaps carry their beat; the same figure swaying slowly twice as far carries less of it
    assert P.generated_beat(j, 0, 1.5) > 0.8
    sway = j.copy()
    limbs = [i for i in P.CUE_JOINT_INDICES if i != JOINT_INDEX["Hips"]]  # the signal is root-relative
    sway[:, limbs, 0] += 0.5 * np.sin(2 * np.pi * 0.4 * t)[:, None]
    assert P.generated_beat(sway, 0, 1.5) < 0.5 * P.generated_beat(j, 0, 1.5)
    assert P.rhythm_hit(1.09, 1.0) and P.rhythm_hit(0.91, 1.0)
    assert not P.rhythm_hit(1.11, 1.0) and not P.rhythm_hit(0.89, 1.0)


# ---- aggregation on hand-made numbers --------------------------------------------------------

def _rec(jd_cue, jd_text, rh=None, rt=None, jit=(2.0, 1.0), fsr=(0.1, 0.2), pen=(1.0, 0.0)):
    return dict(jd_cue=jd_cue, jd_text=jd_text, jitter_cue=jit[0], jitter_text=jit[1], fsr_cue=fsr[0],
                fsr_text=fsr[1], pen_cue=pen[0], pen_text=pen[1], rhythm_cue=rh, rhythm_text=rt)


def test_family_stats_known_answers():
    s = P.family_stats([_rec(0.1, 0.4, True, False), _rec(0.3, 0.4, False, False), _rec(0.2, 0.4, True, None)])
    assert s["jd_cue"] == pytest.approx(0.2) and s["jd_text"] == pytest.approx(0.4)
    assert s["jd_ratio"] == pytest.approx(0.5)  # ratio of the means, not mean of ratios
    assert s["r_jitter"] == pytest.approx(2.0) and s["r_fsr"] == pytest.approx(0.5)
    assert s["pen_cue"] == pytest.approx(1.0) and s["pen_text"] == 0.0
    assert (s["rhythm_cue_hits"], s["rhythm_cue_total"]) == (2, 3) and s["rhythm_cue_share"] == pytest.approx(2 / 3)
    assert (s["rhythm_text_hits"], s["rhythm_text_total"]) == (0, 2)
    beats = [dict(_rec(0.1, 0.4, True, False), beat_cue=0.2, beat_text=0.1, beat_known=0.9), _rec(0.3, 0.4, False, False)]
    s = P.family_stats(beats)  # the beat shares: means over the records that have them
    assert (s["beat_cue"], s["beat_text"], s["beat_known"]) == pytest.approx((0.2, 0.1, 0.9))
    s = P.family_stats([_rec(0.1, 0.2, fsr=(0.1, 0.0))])
    assert "beat_cue" not in s and math.isnan(s["r_fsr"]) and math.isnan(s["rhythm_cue_share"]) and s["rhythm_cue_total"] == 0
    with pytest.raises(ValueError):
        P.family_stats([])


def test_summarize_known_answers():
    def fam(part, kind, ratio, hits=0, total=0, t_hits=0):
        return dict(part=part, prompt_kind=kind, jd_ratio=ratio, rhythm_cue_hits=hits, rhythm_cue_total=total,
                    rhythm_text_hits=t_hits)
    rows = [fam("hdm05", "neutral", r) for r in (0.9, 0.5, 0.7, 0.6)] + \
           [fam("hdm05", "descriptive", r) for r in (0.8, 1.0, float("nan"))] + \
           [fam("authored", "neutral", 0.4, 3, 4, 1), fam("authored", "neutral", 0.8, 1, 4),
            fam("authored", "neutral", 0.5), fam("authored", "descriptive", 0.9, 2, 2)]
    s = P.summarize(rows)
    assert s["hdm05_neutral_median_ratio"] == pytest.approx(0.65)  # median of 0.5, 0.6, 0.7, 0.9
    assert s["hdm05_descriptive_median_ratio"] == pytest.approx(0.9)  # NaN left out
    assert s["authored_neutral_median_ratio"] == pytest.approx(0.5)
    assert s["authored_descriptive_median_ratio"] == pytest.approx(0.9)
    assert (s["authored_rhythm_hits"], s["authored_rhythm_total"]) == (6, 10)
    assert s["authored_rhythm_share"] == pytest.approx(0.6) and s["authored_rhythm_text_share"] == pytest.approx(0.1)
    assert s["authored_rhythm_neutral_share"] == pytest.approx(0.5)
    assert s["authored_rhythm_descriptive_share"] == pytest.approx(1.0)
    empty = P.summarize([])
    assert math.isnan(empty["hdm05_neutral_median_ratio"]) and empty["authored_rhythm_total"] == 0


def test_select_takes_spreads_over_actors():
    takes = [dict(name=f"a{i}", actor="a") for i in range(5)] + [dict(name="b0", actor="b"), dict(name="c0", actor="c")]
    picked = R.select_takes(takes, 3, np.random.default_rng(0))
    assert sorted(t["actor"] for t in picked) == ["a", "b", "c"]
    assert len(R.select_takes(takes, 10, np.random.default_rng(0))) == 7
    assert [t["name"] for t in R.select_takes(takes, 4, np.random.default_rng(5))] == \
           [t["name"] for t in R.select_takes(takes, 4, np.random.default_rng(5))]


def test_hdm05_prompt_table():
    assert P.hdm05_family("squat1Reps") == ("squat", "a person does squats")
    assert P.hdm05_family("hopBothLegs1hops")[1] == "a person hops on both legs"
    assert P.hdm05_family("rotateArmsBothBackward1Reps")[1] == "a person circles the arms backward"
    assert P.hdm05_family("lieDownFloor")[1] == "a person lies down on the floor"
    assert len({v[0] for v in P.HDM05_PROMPTS.values()}) == 11
    with pytest.raises(ValueError, match="unknown HDM05 class"):
        P.hdm05_family("cartwheel")


# ---- end to end ------------------------------------------------------------------------------

def test_quick_run_writes_md_and_json_and_keeps_an_earlier_label(tmp_path):
    out = tmp_path / "ood.md"
    base = ["--quick", "--parts", "authored", "--families", "hops", "--out", str(out)]
    assert E.main(base + ["--label", "before"], log=lambda m: None) == 0
    first = json.loads(out.with_suffix(".json").read_text())["runs"]["before"]
    assert E.main(base + ["--label", "after", "--seed", "1"], log=lambda m: None) == 0
    store = json.loads(out.with_suffix(".json").read_text())
    assert list(store["runs"]) == ["before", "after"]
    assert store["runs"]["before"] == first  # kept as it was
    run = store["runs"]["after"]
    fams = run["families"]
    assert [(f["part"], f["family"], f["prompt_kind"]) for f in fams] == \
           [("authored", "hops", "neutral"), ("authored", "hops", "descriptive")]
    for f in fams:
        assert f["generations"] == 1 and f["rhythm_cue_total"] == 1 and f["jd_cue"] > 0 and f["jd_text"] > 0
        assert f["jd_ratio"] == pytest.approx(f["jd_cue"] / f["jd_text"], rel=1e-4)
    assert run["summary"]["authored_rhythm_total"] == 2
    assert run["loco"]["status"] == "not run" and run["threads"] == 1
    case = run["cases"][0]
    assert case["known_hz"] is not None and case["view"] == "side" and case["proportions"] == "human"
    md = out.read_text()
    summary = md.split("## Summary")[1].split("\n## ")[0]
    assert "`before`" in summary and "`after`" in summary  # both columns
    assert "## `before`" in md and "## `after`" in md
    assert "HDM05: not run" in md and "Not run: no --graph-loco given" in md
    # re-running a label replaces it in place
    assert E.main(base + ["--label", "before", "--seed", "2"], log=lambda m: None) == 0
    store = json.loads(out.with_suffix(".json").read_text())
    assert list(store["runs"]) == ["before", "after"] and store["runs"]["before"]["seeds"] == [2000]


def test_guidance_options_reach_the_cue_generations_only(tmp_path):
    """--cue-scale / --cond-scale change the cue-guided motions (and are recorded), not the text-only
    reference, which keeps the runtime's defaults."""
    out = tmp_path / "ood.md"
    base = ["--quick", "--parts", "authored", "--families", "hops", "--out", str(out)]
    assert E.main(base + ["--label", "default"], log=lambda m: None) == 0
    assert E.main(base + ["--label", "tc", "--cue-scale", "1", "--cond-scale", "1"], log=lambda m: None) == 0
    runs = json.loads(out.with_suffix(".json").read_text())["runs"]
    assert runs["default"]["options"] == {} and runs["tc"]["options"] == {"cue_scale": 1.0, "cond_scale": 1.0}
    d, t = runs["default"]["families"][0], runs["tc"]["families"][0]
    assert t["jd_text"] == d["jd_text"] and t["jd_cue"] != d["jd_cue"]
    assert "cue_scale=1.0, cond_scale=1.0" in out.read_text()


def test_hdm05_part_with_a_fake_reader(tmp_path):
    """Until anyact_training.data.ood_data exists: takes shaped like load_hdm05's (name, cls, actor,
    motion at 20 fps on our skeleton), here short generated motions."""
    import anyact_runtime
    motions = [anyact_runtime.generate(text="a person walks", seconds=s, seed=k) for k, s in enumerate((1.6, 2.4))]
    takes = [dict(name=f"HDM_{a}_squat1Reps_00{k}_120", cls="squat1Reps", actor=a, motion=m)
             for k, (a, m) in enumerate(zip(("bd", "tr"), motions))]
    takes.append(dict(name="HDM_bd_hopBothLegs1hops_001_120", cls="hopBothLegs1hops", actor="bd", motion=motions[0]))
    seen = []

    def loader(root):
        seen.append(root)
        return takes

    out = tmp_path / "ood.md"
    rc = E.main(["--quick", "--parts", "hdm05", "--families", "squat", "--takes", "2", "--out", str(out),
                 "--hdm05", str(tmp_path / "hdm05"), "--label", "fake"], hdm05_loader=loader, log=lambda m: None)
    assert rc == 0 and seen == [tmp_path / "hdm05"]
    run = json.loads(out.with_suffix(".json").read_text())["runs"]["fake"]
    fams = run["families"]
    assert [(f["family"], f["prompt_kind"]) for f in fams] == [("squat", "neutral"), ("squat", "descriptive")]
    assert fams[1]["prompt"] == "a person does squats" and fams[0]["prompt"] == "a person moves"
    assert all(f["generations"] == 2 and f["takes"] == 2 and f["rhythm_cue_total"] == 0 for f in fams)
    assert {c["take"] for c in run["cases"]} == {t["name"] for t in takes[:2]}
    assert {c["frames"] for c in run["cases"]} == {32, 48}
    assert run["summary"]["hdm05_neutral_families"] == 1
    assert np.isfinite(run["summary"]["hdm05_neutral_median_ratio"])
    md = out.read_text()
    assert "| hdm05 | squat | neutral" in md and "Authored: not run" in md


def test_eval_ood_does_not_import_torch():
    code = "import sys, anyact_training.eval.ood; sys.exit('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# ---- bad arguments ---------------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["--takes", "0"], "--takes must be >= 1"),
    (["--seeds", "0"], "--seeds must be >= 1"),
    (["--label", "  "], "--label must be a non-empty name"),
    (["--label", "a|b"], "--label must be a non-empty name"),
    (["--out", "results/x.txt"], "--out must be a .md path"),
    (["--parts", "authored,videos"], "unknown part 'videos'"),
    (["--families", "hops,cartwheel"], "unknown family 'cartwheel'"),
    (["--views", "top"], "unknown view 'top'"),
    (["--authored-seconds", "3"], "--authored-seconds must be in"),
    (["--authored-seconds", "12"], "--authored-seconds must be in"),
    (["--graph", "/nonexistent/cue.onnx"], "--graph: cue graph not found"),
    (["--graph-loco", "/nonexistent"], "--graph-loco: cue graph not found"),
    (["--parts", "hdm05", "--families", "hops"], "names no HDM05 family"),
    (["--threads", "0"], "threads must be >= 1"),
    (["--cue-scale", "nan"], "--cue-scale must be"),
    (["--cond-scale", "-1"], "--cond-scale must be"),
])
def test_bad_arguments_give_clear_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        E.parse_args(argv)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_bad_environment_and_candidates(monkeypatch, capsys, tmp_path):
    monkeypatch.setenv("ANYACT_THREADS", "two")
    with pytest.raises(SystemExit):
        E.parse_args([])
    assert "ANYACT_THREADS must be an integer" in capsys.readouterr().err
    monkeypatch.setenv("ANYACT_THREADS", "1")
    with pytest.raises(SystemExit):
        E.parse_args(["--candidates", "0" if R.runtime_supports_candidates() else "4"])
    err = capsys.readouterr().err
    assert ("--candidates must be >= 1" if R.runtime_supports_candidates() else "no candidates= parameter") in err
    not_a_graph = tmp_path / "g.onnx"
    not_a_graph.write_bytes(b"not onnx")
    with pytest.raises(SystemExit):
        E.parse_args(["--graph", str(not_a_graph)])
    assert "--graph: cannot load model graph" in capsys.readouterr().err


def test_missing_data_and_bad_results_file(tmp_path, capsys):
    out = tmp_path / "ood.md"
    rc = E.main(["--quick", "--parts", "hdm05", "--hdm05", str(tmp_path / "none"), "--out", str(out)], log=lambda m: None)
    assert rc == 2 and "--parts authored" in capsys.readouterr().err and not out.exists()
    rc = E.main(["--quick", "--parts", "hdm05", "--out", str(out)], log=lambda m: None,
                hdm05_loader=lambda root: [dict(name="x", cls="cartwheel", actor="a", motion=None)])
    assert rc == 2 and "unknown HDM05 class 'cartwheel'" in capsys.readouterr().err
    out.with_suffix(".json").write_text("{not json")
    rc = E.main(["--quick", "--parts", "authored", "--families", "hops", "--out", str(out)], log=lambda m: None)
    assert rc == 2 and "not readable JSON" in capsys.readouterr().err
    assert out.with_suffix(".json").read_text() == "{not json"  # never overwritten


@pytest.mark.data
def test_every_class_of_the_real_reader_has_a_prompt():
    """With `make ood-data` output present: load_hdm05's classes all map onto the prompt table."""
    from tests.conftest import DATA
    root = DATA / "ood" / "hdm05"
    if not (root / "index.json").exists():
        pytest.skip(f"HDM05 data missing at {root}: run `make ood-data`")
    takes = R.load_hdm05_takes(root)
    families = {P.hdm05_family(t["cls"])[0] for t in takes}
    assert families == {v[0] for v in P.HDM05_PROMPTS.values()}
    assert all(abs(t["motion"].fps - 20.0) < 1e-9 for t in takes)
