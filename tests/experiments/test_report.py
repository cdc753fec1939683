"""`invisible report`: one self-contained HTML page, checked in headless Chromium."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from invisible.cli import app
from invisible.experiments.report import ReportError, build_report
from invisible.runs import RunFolder
from invisible.viz.browser import CHROMIUM, chromium_available, screenshot


def _make_run(root, name="attack-a"):
    run = RunFolder(root / name, {"command": "attack universal", "steps": 3, "seed": 0})
    rows = [{"image": "a.png", "joints": 3}, {"image": "b.png", "joints": 0}]
    run.write_json("metrics.json", {"joint_ratio": 0.25, "total_fail": 0.5, "per_image": rows})
    img = np.zeros((40, 60, 3), np.uint8)
    img[:, :30, 0] = 255  # left half red
    Image.fromarray(img).save(run.figures / "panel.png")
    sub = run.root / "transfer" / "blazepose"
    sub.mkdir(parents=True)
    (sub / "metrics.json").write_text(json.dumps({"total_fail": 0.1}))
    return run.root


def test_report_embeds_everything(tmp_path):
    runs = [_make_run(tmp_path, "attack-a"), _make_run(tmp_path, "attack-b")]
    out = build_report(runs, tmp_path / "report.html", title="T")
    text = out.read_text()
    assert text.count("data:image/png;base64,") == 2
    assert "total_fail" in text and "transfer/blazepose/metrics.json" in text
    assert "b.png" in text and "attack universal" in text
    assert "src=\"http" not in text and "href=\"http" not in text  # self-contained


def test_report_errors(tmp_path):
    with pytest.raises(ReportError, match="not a run folder"):
        build_report([tmp_path], tmp_path / "r.html")
    res = CliRunner().invoke(app, ["report", str(tmp_path), "--out", str(tmp_path / "r.html")])
    assert res.exit_code == 2 and "not a run folder" in res.output


@pytest.mark.skipif(not chromium_available(), reason=f"{CHROMIUM} missing: `make test` installs it")
def test_report_opens_in_chromium(tmp_path):
    out = build_report([_make_run(tmp_path)], tmp_path / "report.html", title="Chromium check")
    png = tmp_path / "shot.png"
    info = screenshot(out.resolve().as_uri(), png)
    assert info["title"] == "Chromium check"
    assert info["images"] == 1  # the embedded figure decoded and loaded
    shot = np.asarray(Image.open(png).convert("RGB")).astype(int)
    red = (shot[..., 0] > 200) & (shot[..., 1] < 60) & (shot[..., 2] < 60)
    assert red.sum() > 500  # the figure's red half is on screen
