"""The poster commands: ``dataset poster`` writes a dataset; ``attack poster`` refuses a wrong folder."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from invisible.cli import app

pytestmark = pytest.mark.mitsuba


def test_dataset_poster_command_writes_and_resumes(tmp_path):
    out = tmp_path / "ds"
    args = [
        "dataset",
        "poster",
        "--variant",
        "same_rotation",
        "--count",
        "2",
        "--spp",
        "1",
        "--people",
        "stand_in",
        "--texture-size",
        "16x16",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "2 rendered, 0 already there" in result.output
    meta = json.loads((out / "meta" / "00001.json").read_text())
    assert meta["rotation_deg"] == 0.0 and meta["texture_size"] == [16, 16]
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0 and "0 rendered, 2 already there" in again.output


def test_attack_poster_command_refuses_a_folder_that_is_no_dataset(tmp_path):
    out = tmp_path / "run"
    result = CliRunner().invoke(
        app, ["attack", "poster", "--dataset", str(tmp_path / "nothing"), "--out", str(out)]
    )
    assert result.exit_code == 2
    assert "not a poster dataset (no split.json)" in result.output
    assert not out.exists()  # no half-made run folder
    bad = CliRunner().invoke(
        app, ["dataset", "poster", "--variant", "far", "--count", "1", "--out", str(out)]
    )
    assert bad.exit_code == 2 and "--variant: must be one of all, same_distance" in bad.output
    assert "got 'far'" in bad.output


def test_dataset_poster_size_option_sets_the_board(tmp_path):
    """A 30 cm x 60 cm landscape board facing the camera (rotation 0) projects twice as wide as tall."""
    import yaml

    out = tmp_path / "wide"
    args = ["dataset", "poster", "--variant", "same_rotation", "--count", "1", "--spp", "1", "--people",
            "stand_in", "--poster-size", "30x60", "--out", str(out)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    corners = json.loads((out / "meta" / "00000.json").read_text())["corners_px"]
    xs, ys = [c[0] for c in corners], [c[1] for c in corners]
    assert (max(xs) - min(xs)) / (max(ys) - min(ys)) == pytest.approx(2.0, rel=0.03)
    poster = yaml.safe_load((out / "config.yaml").read_text())["settings"]["poster"]
    assert (poster["height_cm"], poster["width_cm"]) == (30.0, 60.0)
    bad = CliRunner().invoke(app, [*args[:-2], "--poster-size", "60", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "poster size '60': expected HEIGHTxWIDTH in cm" in bad.output
    assert not (tmp_path / "bad").exists()
