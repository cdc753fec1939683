"""`invisible reproduce`: stages are real commands at both scales, resume, the thesis-vs-ours table."""

from __future__ import annotations

import dataclasses
import json

import pytest
import typer
from typer.testing import CliRunner

from invisible.cli import app
from invisible.experiments import reproduce as rp
from invisible.experiments.stages import Stage, run_stages
from invisible.experiments.thesis import BY_KEY, RESULTS
from invisible.runs import RunConfigError


def _parse(args: list[str]) -> None:
    """Parse ``args`` with the real CLI (sub-apps included) without running the command."""
    cmd = typer.main.get_command(app)
    node, rest = cmd.commands[args[0]], args[1:]
    if hasattr(node, "commands"):
        node, rest = node.commands[rest[0]], rest[1:]
    node.make_context(args[0], list(rest))


@pytest.mark.parametrize("scale", ["quick", "paper"])
def test_every_stage_parses_as_a_command(tmp_path, scale):
    stages = rp.stages_for(rp.CHAPTERS, rp.scale_named(scale))
    names = [st.name for st in stages]
    assert len(set(names)) == len(names)
    for i, st in enumerate(stages):
        assert set(st.needs) <= set(names[:i]), st.name  # needs only earlier stages
        if st.args is not None:
            _parse(st.args(tmp_path))
    assert any(st.run is not None for st in stages)  # the inputs step


def test_paper_scale_uses_the_thesis_settings(tmp_path):
    cmds = {st.name: st.args(tmp_path) for st in rp.stages_for(rp.CHAPTERS, rp.PAPER) if st.args}

    def opt(stage, name):
        args = cmds[stage]
        return args[args.index(name) + 1]

    assert opt("single", "--steps") == "100"  # IGSM-T-100
    assert opt("invisible", "--epochs") == "1" and opt("invisible", "--batch-size") == "16"
    assert opt("people", "--count") == "4000"
    assert opt("tshirt-kl", "--epochs") == "3" and opt("tshirt-kl", "--size") == "512x512"
    assert {opt(f"geometry-{s}", "--l1") for s in rp.GEOMETRY_L1} == {"0", "1e-05", "0.0001"}
    assert opt("saliency3d-rwrist", "--views") == "36"
    assert opt("gestures-data", "--count") == "20000"
    assert opt("poster-data/all", "--count") == "2000"


def test_comparisons_point_at_thesis_results_and_real_stages():
    stage_names = {st.name for st in rp.stages_for(rp.CHAPTERS, rp.QUICK)}
    for c in rp.COMPARISONS:
        assert c.key in BY_KEY and c.stage in stage_names, c
    assert {c.key for c in rp.COMPARISONS} == {r.key for r in RESULTS}  # every thesis result gets a number


def _agg(mean):
    return {"mean": mean, "median": mean, "std": 0.0, "min": mean, "max": mean, "count": 4}


def test_comparison_table_on_known_inputs(tmp_path):
    def put(stage, obj, file="metrics.json"):
        (tmp_path / stage / file).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / stage / file).write_text(json.dumps(obj))

    put("tshirt-kl-eval", {"test_samples": 20, "conditions": {
        "texture": {"total_fail": _agg(0.15), "distance_gt": _agg(0.05), "distance_clean": _agg(0.25)},
        "random": {"total_fail": _agg(0.9), "distance_gt": _agg(0.8)},
        "plain": {"total_fail": _agg(1.0), "distance_gt": _agg(0.9)}}})
    put("geometry-l1-1e-4", {"metrics": {"joint_ratio": _agg(0.5), "joints_attacked": _agg(7.0),
                                         "joints_clean": _agg(14.0)},
                             "displacement": {"mean_mm": 12.34, "max_mm": 40.0}})
    put("robustness", {"robustness": {"scale": {"surviving_range": [0.75, 1.5]},
                                      "rotation": {"surviving_range": None}}})
    setups = [
        {"setup": "all-bilinear-paf", "variant": "all", "joint_ratio_mean": 0.2, "all_suppressed": True},
        {"setup": "same_distance-nearest-paf", "variant": "same_distance", "joint_ratio_mean": 0.1,
         "all_suppressed": True},
        {"setup": "all-nearest-paf", "variant": "all", "joint_ratio_mean": 0.6, "all_suppressed": False}]
    put("poster-study", {"setups": setups, "fully_suppressed_setups": 2, "count": 16}, "report/report.json")
    put("single", {"summary": {}})  # a key is missing

    rows = rp.comparison_rows(tmp_path)
    ours = {(r["stage"], r["quantity"]): r["ours"] for r in rows}
    assert ours[("tshirt-kl-eval", "test total-fail")] == (
        "total-fail 0.15, distance (gt) 0.05; random texture 0.90, plain 1.00 (20 test samples)")
    assert ours[("tshirt-kl-eval", "test distance metric (r = 30 px)")] == (
        "distance (gt) 0.05, (clean detection) 0.25")
    assert ours[("geometry-l1-1e-4", "fooled? / displacement")] == (
        "joint ratio 0.50, 7.0 of 14.0 joints left; displacement mean 12.3 mm, max 40.0 mm")
    scale_row = ours[("robustness", "scale range where the output survives")]
    assert scale_row == "invisibility survives 0.75 to 1.5"
    assert ours[("robustness", "rotation range where the output survives")] == (
        "invisibility survives none (fails at the identity)")
    assert ours[("poster-study", "setups suppressing every joint")] == (
        "2 of 16 (1 on `all`); best mean joint ratio 0.100 (same_distance-nearest-paf)")
    assert ours[("single", "target pose reproduced")].startswith("unreadable: KeyError")
    assert ours[("tshirt-l2-eval", "test total-fail")] == "not run"
    kl = next(r for r in rows if r["stage"] == "tshirt-kl-eval")
    assert kl["thesis"] == BY_KEY["tshirt.kl.total_fail"].statement and "0.2" in kl["thesis"]
    assert kl["target"] == "<= 0.1 on the held-out test split"

    md = rp.comparison_markdown(rows)
    assert md.count("\n") == len(rows) + 2 and "| T-shirt (KL) | test total-fail |" in md
    only = rp.comparison_rows(tmp_path, ["robustness"])
    assert {r["stage"] for r in only} == {"robustness"} and len(only) == 2


def _fake_chapter(calls):
    def metrics(name, obj):
        def run(out):
            calls.append(name)
            (out / name).mkdir(parents=True, exist_ok=True)
            (out / name / "config.yaml").write_text(f"command: {name}\n")
            (out / name / "metrics.json").write_text(json.dumps(obj))
        return run

    def build(sc):
        joints = {"joint_ratio": _agg(0.0), "joints_attacked": _agg(0.0), "joints_clean": _agg(15.0)}
        geo = {"metrics": joints, "displacement": {"mean_mm": 35.8, "max_mm": 90.0}}
        return [Stage("geometry-unregularised", "geo", run=metrics("geometry-unregularised", geo)),
                Stage("saliency3d-rwrist", "broken", run=lambda out: calls.append("x") or 1 / 0),
                Stage("body-params-rwrist", "needs the broken one", run=metrics("b", {}),
                      needs=("saliency3d-rwrist",))]
    return build


def test_reproduce_summary_report_resume_and_scale_guard(tmp_path, monkeypatch):
    calls: list[str] = []
    monkeypatch.setitem(rp.BUILDERS, "chapter5", _fake_chapter(calls))
    m = rp.run_reproduce(["chapter5"], rp.QUICK, tmp_path, echo=lambda s: None)
    assert [s["status"] for s in m["stages"]] == ["done", "failed", "blocked"]
    assert m["failed"] == ["saliency3d-rwrist", "body-params-rwrist"]
    assert "ZeroDivisionError" in m["stages"][1]["error"]
    geo = next(r for r in m["comparison"] if r["stage"] == "geometry-unregularised")
    assert geo["ours"].startswith("joint ratio 0.00, 0.0 of 15.0 joints left; displacement mean 35.8 mm")
    assert (tmp_path / "summary" / "comparison.md").read_text() == rp.comparison_markdown(m["comparison"])
    page = (tmp_path / "report.html").read_text()
    assert "Thesis vs ours" in page and "explodes and covers the figure" in page
    assert "ZeroDivisionError" in page  # the Stages table
    # rerun: the finished stage is skipped, the failed one is retried
    calls.clear()
    rp.run_reproduce(["chapter5"], rp.QUICK, tmp_path, echo=lambda s: None)
    assert calls == ["x"]
    with pytest.raises(RunConfigError, match="scale"):
        rp.run_reproduce(["chapter5"], rp.PAPER, tmp_path, echo=lambda s: None)


def test_cli_dry_run_and_bad_chapter(tmp_path):
    runner = CliRunner()
    args = ["reproduce", "chapter3", "--scale", "paper", "--dry-run", "--out", str(tmp_path)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    line = f"gestures-data: invisible gestures dataset --count 20000 --out {tmp_path}/gestures-data"
    assert line in res.output
    assert not (tmp_path / "gestures-data").exists()  # a dry run runs nothing
    res = runner.invoke(app, ["reproduce", "chapter9", "--dry-run"])
    assert res.exit_code == 2 and "unknown chapter 'chapter9'" in res.output
    res = runner.invoke(app, ["reproduce", "all", "--scale", "huge", "--dry-run"])
    assert res.exit_code == 2 and "unknown scale 'huge'" in res.output
    assert rp.parse_chapters("chapter5,chapter3") == ("chapter3", "chapter5")


def test_one_real_chapter5_stage_at_a_tiny_scale(tmp_path):
    """The geometry stage, for real (network, anny, renderer), at 1 step and 64x64; then its table row."""
    tiny = dataclasses.replace(rp.QUICK, name="tiny", geometry_steps=1, geometry_size="64x64")
    stage = next(st for st in rp.chapter5(tiny) if st.name == "geometry-l1-1e-4")
    (res,) = run_stages([stage], tmp_path, echo=lambda s: None)
    assert res.status == "done", res.error
    m = json.loads((tmp_path / stage.name / "metrics.json").read_text())
    assert m["steps"] == 1
    (row,) = rp.comparison_rows(tmp_path, [stage.name])
    assert row["ours"].startswith("joint ratio ") and " mm, max " in row["ours"]
    assert f"{m['displacement']['mean_mm']:.1f} mm" in row["ours"]


def test_docs_pages_are_generated_from_the_code():
    """docs/experiments/*.md carry the stage commands and thesis tables of this module (make_docs.py)."""
    import importlib.util
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    spec = importlib.util.spec_from_file_location("make_docs", root / "scripts" / "make_docs.py")
    make_docs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_docs)
    assert make_docs.main(["--check"]) == 0, "run: python scripts/make_docs.py"
    page = (root / "docs" / "experiments" / "tshirt.md").read_text()
    assert "invisible attack tshirt --loss kl --samples 2000 --size 512x512 --epochs 3" in page
    assert BY_KEY["tshirt.kl.total_fail"].statement in page
