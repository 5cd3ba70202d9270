"""Metrics: known answers on the ×100 scale, CIDEr-D by hand, input errors, SPICE real-or-absent logic.

The Java-backed test scores everything in one Scorer (one PTBTokenizer call and one METEOR start per score()).
"""
from __future__ import annotations

import importlib.util
import math
import shutil
import sys
import zipfile
from pathlib import Path

import pytest

from crt_core.evaluation import metrics
from crt_core.evaluation.metrics import (CORENLP_JARS, MetricsInputError, ScoreResult, Scorer, cider_d, parse_java_version,
                              selection_metric, spice_command, spice_status, validate_inputs)

HAS_JAVA = shutil.which("java") is not None
needs_java = pytest.mark.skipif(not HAS_JAVA, reason="java is not on PATH (PTBTokenizer and METEOR need it)")

REFS = {
    "1.png#0": ["move the red can in the top left box to the lower right bin",
                "put the red can into the bottom right box"],
    "1.png#1": ["pick up the green sachet and put it in the upper left box"],
    "2.png#0": ["take the blue cup from the upper left box and place it in the bottom left one",
                "move the blue cup to the lower left container"],
    "2.png#1": ["bring the white tissue box to the right top corner"],
}


# ---------------------------------------------------------------------------------------------------- CIDEr-D


def test_cider_d_matches_hand_computation() -> None:
    """Two samples, idf = log 2 for every n-gram, so only the counts matter.

    A: "a b" vs ["a b"]: unigram and bigram cosines are 1, tri/4-gram vectors are empty → (1+1+0+0)/4·10 = 5.
    B: "c e" vs ["c d"]: unigram cosine 1/2 (unseen "e" still gets idf log 2), bigram 0 → 0.5/4·10 = 1.25.
    """
    mean, per = cider_d({"A": "a b", "B": "c e"}, {"A": ["a b"], "B": ["c d"]})
    assert per == pytest.approx([5.0, 1.25])
    assert mean == pytest.approx(3.125)


def test_cider_d_clips_repeated_words() -> None:
    """"c c" vs ["c d"]: clipped dot min(2L, L)·L = L², norms 2L·√2L → 1/(2√2) (unclipped would be 1/√2)."""
    _, per = cider_d({"A": "a b", "B": "c c"}, {"A": ["a b"], "B": ["c d"]})
    assert per[1] == pytest.approx(10 * (1 / (2 * math.sqrt(2))) / 4)


def test_cider_d_gaussian_length_penalty() -> None:
    """"a a" vs ["a a a a a a a a"]: both cosines 1, length gap 6 (in bigrams) → ·exp(-36/72), σ = 6."""
    _, per = cider_d({"C": "a a", "D": "b c"}, {"C": ["a a a a a a a a"], "D": ["b c"]})
    assert per[0] == pytest.approx(5.0 * math.exp(-0.5))
    assert per[1] == pytest.approx(5.0)


def test_cider_d_multiple_references_averaged() -> None:
    """One matching and one disjoint reference: the per-reference scores are averaged (÷ number of refs)."""
    _, per = cider_d({"A": "a b", "B": "c d"}, {"A": ["a b", "x y"], "B": ["c d"]})
    # df(a)=df(b)=df(ab)=1 over N=2 samples → idf log 2; vs "x y" the cosine is 0.
    assert per[0] == pytest.approx(5.0 / 2)


# ---------------------------------------------------------------------------------------------------- inputs


@pytest.mark.parametrize("cands,refs,match", [
    ({"a": "x"}, {"b": ["x"]}, r"different ids.*'a'.*'b'"),
    ({"a": "x", "b": "y"}, {"a": ["x"]}, r"1 candidate id\(s\) without references.*'b'"),
    ({}, {}, "no samples"),
    ({"a": ["x"]}, {"a": ["x"]}, r"candidates\['a'\]: expected one string"),
    ({"a": "x"}, {"a": "x"}, r"references\['a'\]: expected a list"),
    ({"a": "x"}, {"a": []}, r"references\['a'\]: empty list"),
    ({"a": "x"}, {"a": ["ok", 3]}, r"references\['a'\]\[1\]: expected a string"),
    ({"a": "x"}, {"a": ["ok", "  "]}, r"references\['a'\]\[1\]: blank"),
    ({1: "x"}, {1: ["x"]}, r"id 1 is int"),
    ([("a", "x")], {"a": ["x"]}, "candidates: expected a dict"),
])
def test_validate_inputs_names_the_key(cands, refs, match) -> None:
    with pytest.raises(MetricsInputError, match=match):
        validate_inputs(cands, refs)


def test_validate_accepts_empty_candidate() -> None:
    validate_inputs({"a": ""}, {"a": ["a ref"]})


# ---------------------------------------------------------------------------------------------------- SPICE logic


def test_spice_status_reports_missing_jars(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(metrics.SPICE_LIB_ENV, str(tmp_path))
    ok, reason = spice_status()
    if HAS_JAVA:
        assert not ok
        assert CORENLP_JARS[0] in reason and CORENLP_JARS[1] in reason and str(tmp_path) in reason
        assert "fetch_spice_jars.py" in reason
    (tmp_path / CORENLP_JARS[0]).write_bytes(b"")
    ok, reason = spice_status()
    assert not ok and CORENLP_JARS[1] in reason and CORENLP_JARS[0] + "," not in reason
    monkeypatch.setenv(metrics.SPICE_LIB_ENV, str(tmp_path / "nowhere"))
    ok, reason = spice_status()
    assert not ok and ("does not exist" in reason or "not found on PATH" in reason)


def test_spice_status_available_with_fake_jars(tmp_path: Path) -> None:
    for name in CORENLP_JARS:
        (tmp_path / name).write_bytes(b"")
    ok, reason = spice_status(lib_dir=tmp_path)
    assert ok == HAS_JAVA
    if HAS_JAVA:
        assert reason.startswith("ok") and str(tmp_path) in reason
    ok, reason = spice_status(lib_dir=tmp_path, java="no-such-java-binary")
    assert not ok and "not found on PATH" in reason


def test_spice_command_java17(tmp_path: Path) -> None:
    for name in CORENLP_JARS:
        (tmp_path / name).write_bytes(b"")
    spice_jar = tmp_path / "spice" / "spice-1.0.jar"
    cmd = spice_command(spice_jar, tmp_path, "in.json", "out.json", java="/usr/bin/java", java_major=17)
    assert cmd[0] == "/usr/bin/java" and "-Xmx8G" in cmd
    opened = [cmd[i + 1] for i, tok in enumerate(cmd) if tok == "--add-opens"]
    assert opened == [f"java.base/{p}=ALL-UNNAMED" for p in
                      ("java.lang", "java.math", "java.util", "java.util.concurrent", "java.net", "java.text")]
    assert "-cache" not in cmd and "-jar" not in cmd
    classpath = cmd[cmd.index("-cp") + 1].split(":")
    assert classpath[0] == str(spice_jar)
    assert str(tmp_path / CORENLP_JARS[0]) in classpath and str(tmp_path / CORENLP_JARS[1]) in classpath
    assert classpath[-1] == str(spice_jar.parent / "lib" / "*")
    main = cmd.index("edu.anu.spice.SpiceScorer")
    assert main > cmd.index("-cp") > max(i for i, t in enumerate(cmd) if t == "--add-opens")
    assert cmd[main + 1:] == ["in.json", "-out", "out.json", "-subset", "-silent"]


def test_spice_command_java8_and_cache(tmp_path: Path) -> None:
    cmd = spice_command(tmp_path / "spice-1.0.jar", tmp_path, "i", "o", java_major=8, cache_dir="/c",
                        max_heap="2G")
    assert "--add-opens" not in cmd and "-Xmx2G" in cmd
    assert cmd[cmd.index("-cache") + 1] == "/c"


@pytest.mark.parametrize("text,major", [('openjdk version "17.0.15" 2025-04-15', 17),
                                        ('java version "1.8.0_292"', 8), ('openjdk version "21" 2023', 21),
                                        ("garbage", None)])
def test_parse_java_version(text: str, major: int | None) -> None:
    assert parse_java_version(text) == major


def test_selection_metric() -> None:
    per: dict = {}
    nan = ScoreResult({"BLEU4": 1, "ROUGE-L": 1, "METEOR": 1, "CIDEr-D": 1, "SPICE": float("nan")}, False,
                      "SPICE unavailable: x", per, 1)
    real = ScoreResult({"BLEU4": 1, "ROUGE-L": 1, "METEOR": 1, "CIDEr-D": 1, "SPICE": 40.0}, True, "ok", per, 1)
    assert selection_metric(nan) == "CIDEr-D" and selection_metric(real) == "SPICE"
    assert selection_metric({"SPICE": float("nan"), "CIDEr-D": 1.0}) == "CIDEr-D"
    assert nan.to_json()["scores"]["SPICE"] is None and nan.to_json()["selection_metric"] == "CIDEr-D"


def test_fetch_script_extracts_jars_from_zip(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location(
        "fetch_spice_jars", Path(__file__).resolve().parents[1] / "data_scripts" / "fetch_spice_jars.py")
    fetch = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fetch)
    fake_jar = tmp_path / "fake.jar"
    with zipfile.ZipFile(fake_jar, "w") as jar:
        jar.writestr("META-INF/MANIFEST.MF", "Manifest-Version: 1.0\n")
    archive = tmp_path / "corenlp.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for name in CORENLP_JARS:
            z.write(fake_jar, f"stanford-corenlp-full-2015-12-09/{name}")
    lib = tmp_path / "lib"
    assert fetch.main(["--zip", str(archive), "--lib", str(lib)]) == 0
    assert all(zipfile.is_zipfile(lib / name) for name in CORENLP_JARS)
    assert spice_status(lib_dir=lib)[0] == HAS_JAVA
    assert fetch.main(["--zip", str(tmp_path / "missing.zip"), "--lib", str(tmp_path / "x"), "--force"]) == 2


# ---------------------------------------------------------------------------------------------------- Java


@needs_java
def test_score_known_answers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(metrics.SPICE_LIB_ENV, str(tmp_path))     # no CoreNLP 3.6.0 jars here
    monkeypatch.setenv("CRT_METEOR_SERVER", "0")                  # this counts the scorer's own METEOR starts
    starts = []

    class CountingMeteor(metrics.Meteor):
        def __init__(self, **kwargs: object) -> None:
            starts.append(1)
            super().__init__(**kwargs)

    monkeypatch.setattr(metrics, "Meteor", CountingMeteor)
    identical = {k: v[0] for k, v in REFS.items()}
    shouted = {k: v[0].upper().replace(" box", ", box") + "." for k, v in REFS.items()}
    disjoint = {k: "zebra quantum xylophone" for k in REFS}
    with_empty = dict(identical, **{"1.png#1": ""})
    with Scorer() as scorer:
        same = scorer.score(identical, REFS)
        none = scorer.score(disjoint, REFS)
        empty = scorer.score(with_empty, REFS)
        loud = scorer.score(shouted, REFS)
        with pytest.raises(MetricsInputError, match="2.png#1"):
            scorer.score({k: v for k, v in identical.items() if k != "2.png#1"}, REFS)
    assert set(same) == {"BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "SPICE"}
    # the ×100 scale: a perfect match is ~100 for BLEU/ROUGE/METEOR, and CIDEr-D (×10 built in) far above 100
    assert same["BLEU4"] == pytest.approx(100.0, abs=0.01)
    assert same["ROUGE-L"] == pytest.approx(100.0)
    assert 95.0 < same["METEOR"] <= 100.0
    assert same["CIDEr-D"] > 150.0
    for name in ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D"):
        assert none[name] == pytest.approx(0.0, abs=1e-3), name
        assert math.isfinite(empty[name]) and empty[name] < same[name], name
        assert empty.per_sample[name]["1.png#1"] == pytest.approx(0.0, abs=1e-6), name
        assert set(same.per_sample[name]) == set(REFS)
    assert len(starts) == 1                                   # one METEOR start for four score() calls
    # case and punctuation are removed by the PTB tokenisation before scoring
    for name in ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D"):
        assert loud[name] == pytest.approx(same[name]), name
    # SPICE is absent, not zero, and the reason comes with the result
    for result in (same, none, empty):
        assert math.isnan(result["SPICE"]) and not result.spice_available
        assert "stanford-corenlp-3.6.0.jar" in result.spice_status
        assert selection_metric(result) == "CIDEr-D"
        assert "SPICE" not in result.per_sample


@needs_java
def test_ptb_tokenize_keeps_alignment() -> None:
    out = metrics.ptb_tokenize(["Move the Red can.", "", "put it in the top-left box!\nnow", "that's it", ""])
    assert out == ["move the red can", "", "put it in the top-left box now", "that 's it", ""]
    assert metrics.ptb_tokenize(["", " "]) == ["", ""]


@needs_java
def test_spice_required_raises_when_absent(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(metrics.SPICE_LIB_ENV, str(tmp_path))
    monkeypatch.setattr(metrics, "Meteor", _NoMeteor)     # no METEOR start needed for this check
    with pytest.raises(RuntimeError, match="SPICE unavailable"):
        Scorer(spice="required").score({"a": "a b"}, {"a": ["a b"]})
    off = Scorer(spice="off").score({"a": "a b", "b": "c"}, {"a": ["a b"], "b": ["c d"]})
    assert math.isnan(off["SPICE"]) and "disabled" in off.spice_status


class _NoMeteor:
    """A stand-in for the METEOR process in tests that check only the SPICE branch (METEOR is tested above)."""

    def __init__(self, **_: object) -> None:
        pass

    def score(self, candidates, references):
        return 0.5, [0.5] * len(candidates)

    def close(self) -> None:
        pass


def test_scorer_rejects_bad_spice_mode() -> None:
    with pytest.raises(ValueError, match="spice must be"):
        Scorer(spice="maybe")


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


@pytest.mark.skipif(shutil.which("java") is None, reason="java not on PATH")
def test_metric_subset_scores_only_what_is_asked():
    score = metrics.score
    refs = {"a": ["move the red can to the top left box", "put the red can in the upper left bin"],
            "b": ["take the blue cup to the lower right box", "bring the blue cup to the bottom right bin"]}
    cands = {"a": "move the red can to the top left box", "b": "take the cup to the left box"}
    sub = score(cands, refs, metrics=("CIDEr-D",))
    assert set(sub) == {"CIDEr-D"}
    full = score(cands, refs)
    assert sub["CIDEr-D"] == pytest.approx(full["CIDEr-D"])
    with pytest.raises(ValueError, match="subset"):
        score(cands, refs, metrics=("BLEU9",))


def test_fast_cider_d_matches_ptb_cider_on_plain_sentences():
    refs = {"a": ["Move the red can to the top left box.", "put the red can in the upper left bin"],
            "b": ["take the blue cup to the lower right box", "bring the blue cup to the bottom right bin"],
            "c": ["grab the green ball and put it in the top right box", "move the green ball to the upper right"]}
    cands = {"a": "move the red can to the top left box", "b": "take the cup to the left box", "c": "move it"}
    fast = metrics.fast_cider_d(cands, refs)["CIDEr-D"]
    assert fast > 0
    if HAS_JAVA:
        assert fast == pytest.approx(metrics.score(cands, refs, metrics=("CIDEr-D",))["CIDEr-D"], rel=1e-6)
