"""``invisible dataset cloth``: a run folder with the simulated T-shirt frames and checks; reruns extend."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from invisible.cli import app

CHEAP = ["--substeps", "2", "--iterations", "4", "--cycle-frames", "30", "--person", "1"]


@pytest.mark.slow
def test_dataset_cloth_writes_frames_and_checks_and_extends(tmp_path):
    out = tmp_path / "cloth"
    r = CliRunner().invoke(app, ["dataset", "cloth", "--frames", "2", *CHEAP, "--out", str(out)])
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["frames"] == 2 and m["frames_from_cache"] == 0 and m["mean_frame_time_s"] > 0
    # Strain is against the rest shape, the skinned T-shirt before it is pushed out of the skin's folds: the
    # start (pushed out) already stretches a few edges of this person by up to 17 %; the cloth relaxes them.
    assert m["max_penetration_mm"] < 3.0
    assert m["max_stretch_percent"] < 15.0 and m["p99_stretch_percent"] < 5.0
    with np.load(out / "artifacts" / "tshirt_frames.npz") as z:
        assert z["vertices"].shape == (2, m["garment_vertices"], 3) and z["uv"].shape == (
            m["garment_vertices"],
            2,
        )
        assert (
            z["body_vertices"].shape[:2] == (2, 13718) and int(z["faces"].max()) == m["garment_vertices"] - 1
        )
        first = z["vertices"].copy()
    assert len((out / "frames.csv").read_text().splitlines()) == 3  # header + 2 frames
    r = CliRunner().invoke(app, ["dataset", "cloth", "--frames", "3", *CHEAP, "--out", str(out)])
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["frames"] == 3 and m["frames_from_cache"] == 2
    with np.load(out / "artifacts" / "tshirt_frames.npz") as z:
        np.testing.assert_array_equal(z["vertices"][:2], first)


def test_dataset_cloth_rejects_an_unknown_gait(tmp_path):
    r = CliRunner().invoke(app, ["dataset", "cloth", "--motion", "dance", "--out", str(tmp_path / "c")])
    assert r.exit_code == 2 and "--motion: must be one of walk, run" in r.output and "got 'dance'" in r.output
