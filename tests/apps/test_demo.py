"""The demo: scores over all truth and over the façades seen, and what it prints."""

import pytest

from facadex.apps.demo import run_demo
from facadex.cli.demo import demo_lines
from facadex.synthetic.street import make_street

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    return run_demo(tmp_path_factory.mktemp("demo"), seed=7, n_buildings=2, width=1024, detector="oracle")


def test_scores_over_all_truth_and_over_the_facades_seen(demo_run):
    s = demo_run.scores
    scene = make_street(7, 2, kind="mixed")
    cov = s.coverage
    assert cov["facades"] == len(scene.facades) and cov["truth_openings"] == len(scene.openings)
    assert 0 < cov["facades_seen"] < cov["facades"] and 0 < cov["truth_openings_seen"] < cov["truth_openings"]
    a, v = s.all_truth["overall"], s.seen["overall"]
    assert a["n_truth"] == cov["truth_openings"] and v["n_truth"] == cov["truth_openings_seen"]
    # openings are only found on façades seen: the same matches, a smaller truth
    assert v["tp"] == a["tp"] > 0 and v["n_pred"] == a["n_pred"]
    assert v["recall"] == pytest.approx(a["recall"] * cov["truth_openings"] / cov["truth_openings_seen"])
    assert 0.5 < v["recall"] <= 1.0 and a["recall"] < v["recall"]
    assert sum(s.unseen.values()) == cov["facades"] - cov["facades_seen"]
    assert all("(" not in reason for reason in s.unseen)  # grouped without their figures


def test_what_the_demo_prints(demo_run):
    text = "\n".join(demo_lines(demo_run, 2, 1024, "oracle"))
    cov = demo_run.scores.coverage
    assert f"({cov['facades_seen']} of {cov['facades']} façades, {cov['truth_openings_seen']} of " in text
    assert f"F1 {demo_run.scores.seen['overall']['f1']:.3f}" in text
    assert f"F1 {demo_run.scores.all_truth['overall']['f1']:.3f}" in text
    assert f"facadex view {demo_run.outputs.city_model} --report {demo_run.outputs.report.parent}" in text
    assert "What it cannot see:" in text
    assert (demo_run.outputs.report.parent / "viewer" / "index.html").is_file()
