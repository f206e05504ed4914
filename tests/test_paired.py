"""The paired bootstrap of eval.condition (anyact_training.eval.paired): known answers, the verdict
sentence, and bad inputs."""
import numpy as np
import pytest

from anyact_training.eval.paired import describe, paired_difference

pytestmark = pytest.mark.torch  # anyact_training (the [train] extra)


def test_identical_methods_differ_by_nothing():
    x = np.random.default_rng(0).uniform(0.1, 0.3, 50)
    s = paired_difference(x, x)
    assert s["mean"] == s["lo"] == s["hi"] == 0.0 and s["new_lower_share"] == 0.0
    assert "contains 0" in describe(s, "b", "b0")


def test_a_constant_shift_is_measured_exactly():
    x = np.random.default_rng(1).uniform(0.1, 0.3, 40)
    s = paired_difference(x - 0.01, x)
    assert s["mean"] == pytest.approx(-0.01) and s["lo"] == pytest.approx(-0.01) and s["hi"] == pytest.approx(-0.01)
    assert s["rel"] == pytest.approx(-0.01 / x.mean()) and s["new_lower_share"] == 1.0
    assert "better than (b0) beyond" in describe(s, "b", "b0")
    assert "worse than (b0) beyond" in describe(paired_difference(x + 0.01, x), "b", "b0")


def test_noise_around_zero_gives_an_interval_around_zero():
    rng = np.random.default_rng(2)
    x = rng.uniform(0.1, 0.3, 100)
    s = paired_difference(x + rng.normal(0, 0.02, 100) - 0.001, x)
    assert s["lo"] < 0 < s["hi"]
    half = (s["hi"] - s["lo"]) / 2
    assert half == pytest.approx(1.96 * 0.02 / 10, rel=0.3)  # the standard error of the mean of 100 takes
    assert s["takes"] == 100


@pytest.mark.parametrize("new, old, msg", [([0.1, 0.2], [0.1], "equal-length"), ([0.1], [0.1], "at least 2"),
                                           ([0.1, np.nan], [0.1, 0.2], "non-finite")])
def test_bad_inputs(new, old, msg):
    with pytest.raises(ValueError, match=msg):
        paired_difference(new, old)


def test_compare_two_results_files(tmp_path, capsys):
    """The CLI pairs one row of two eval.condition JSON files take by take; bad files and rows get
    errors naming what is wrong."""
    import json

    from anyact_training.eval.paired import compare_files, main
    old = [0.10, 0.20, 0.30, 0.40]
    (tmp_path / "old.json").write_text(json.dumps({"jd_min_per_take": {"b0": old, "a": [1, 1, 1, 1]}}))
    (tmp_path / "new.json").write_text(json.dumps({"jd_min_per_take": {"b0": [v - 0.05 for v in old]}}))
    stats, text = compare_files(tmp_path / "new.json", tmp_path / "old.json", "b0")
    assert stats["mean"] == pytest.approx(-0.05) and stats["takes"] == 4 and "better than" in text
    assert main([str(tmp_path / "new.json"), str(tmp_path / "old.json")]) == 0
    assert "-0.0500" in capsys.readouterr().out
    assert main([str(tmp_path / "new.json"), str(tmp_path / "old.json"), "--row", "b"]) == 2
    assert "no row 'b' in jd_min_per_take (rows: b0)" in capsys.readouterr().err
    (tmp_path / "short.json").write_text(json.dumps({"jd_min_per_take": {"b0": old[:3]}}))
    assert main([str(tmp_path / "short.json"), str(tmp_path / "old.json")]) == 2
    assert "runs on the same takes are needed" in capsys.readouterr().err
    assert main([str(tmp_path / "missing.json"), str(tmp_path / "old.json")]) == 2
    assert "not a readable eval.condition JSON file" in capsys.readouterr().err
