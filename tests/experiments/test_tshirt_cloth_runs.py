"""``invisible dataset tshirt --simulate --motion running``: a T-shirt dataset of simulated cloth that
``invisible attack tshirt`` trains on, and the skinned-trained attack tested on the simulated split."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml
from typer.testing import CliRunner

from invisible.bodies import tshirt
from invisible.cli import app

TINY = ["--frames", "3", "--warmup", "1", "--samples", "4", "--test-fraction", "0.25", "--size", "64x64",
        "--people", "2", "--test-people", "1", "--backgrounds", "1", "--substeps", "2", "--iterations", "4"]
ATTACK = ["--epochs", "1", "--batch-size", "3", "--texture-size", "16"]


def _ok(args):
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    return r


@pytest.mark.slow
def test_simulated_dataset_trains_and_tests_the_tshirt_attack(tmp_path, mobilenet, monkeypatch):
    sim, skin = tmp_path / "sim", tmp_path / "skin"
    r = _ok(["dataset", "tshirt", "--simulate", "--motion", "running", *TINY, "--out", str(sim)])
    assert "cloth person_00" in r.output and "cloth.json, garments/" in r.output
    _ok(["dataset", "tshirt", "--skinned", "--motion", "run", *TINY, "--out", str(skin)])
    cfg = yaml.safe_load((sim / "config.yaml").read_text())
    assert cfg["motion"]["gait"] == "run" and cfg["motion"]["garment"] == "simulated"
    assert json.loads((sim / "meta" / "00003.json").read_text())["garment_geometry"] == "simulated"
    with np.load(sim / "garments" / "person_00.npz") as z:
        assert z["tshirt"].shape[0] == 3  # one T-shirt per pool frame
    # Trained on the simulated T-shirts (its own test split): one Adam step over the 3 training samples.
    _ok(["attack", "tshirt", "--dataset", str(sim), *ATTACK, "--out", str(tmp_path / "on-sim")])
    m = json.loads((tmp_path / "on-sim" / "metrics.json").read_text())
    a = m["attack"]
    assert a["steps"] == 1 and a["train_samples"] == 3 and a["test_samples"] == 1
    assert m["config"]["dataset"] == str(sim.resolve()) and m["config"]["test_dataset"] is None
    assert 0 <= m["test"]["total_fail"]["mean"] <= 1
    # Trained on skinned T-shirts, tested on the simulated ones.
    _ok(["attack", "tshirt", "--dataset", str(skin), "--test-dataset", str(sim), *ATTACK,
         "--out", str(tmp_path / "skin-on-sim")])
    m = json.loads((tmp_path / "skin-on-sim" / "metrics.json").read_text())
    assert m["config"]["test_dataset"] == str(sim.resolve()) and m["attack"]["test_samples"] == 1
    from invisible.experiments.eval_images import load_eval_images

    assert list(load_eval_images(tmp_path / "skin-on-sim").names) == ["00003"]  # the simulated test sample
    # The evaluation renders its radial views with the test sample's simulated T-shirt, and the unseen
    # person of its transfer video wears a T-shirt simulated with the test set's settings and warm-up.
    from invisible.data.dressed import load_config
    from invisible.data.dressed_cloth import simulated_tshirt
    from invisible.experiments import tshirt_runs

    drawn = []

    def spy(*args, **kwargs):
        drawn.append(kwargs.get("garment_vertices"))
        return render_views(*args, **kwargs)

    render_views = tshirt_runs.render_views
    monkeypatch.setattr(tshirt_runs, "render_views", spy)
    result = tshirt_runs.evaluate_tshirt(
        mobilenet, tmp_path / "skin-on-sim", azimuths=(0.0,), elevations=(0.0,), frames=2
    )
    assert result["test_samples"] == 1 and result["radial"]["sample"] == 3
    t = result["transfer"]
    assert t["garment_geometry"] == "simulated" and set(t) >= {"run", "walk", "cloth_run", "cloth_walk"}
    assert t["cloth_run"]["max_penetration_mm"] < 3.0
    ev = tmp_path / "skin-on-sim" / "evaluate"
    for gait in ("run", "walk"):  # warm-up 1 + 2 frames simulated, cached
        assert len(list((ev / "checkpoints" / "cloth" / gait).glob("frame_*.npz"))) == 3
    assert (ev / "artifacts" / "running.mp4").is_file()
    from invisible.bodies import load_body_model, sample_people

    body, dcfg = load_body_model(), load_config(sim)
    newcomer = sample_people(dcfg.num_people + 2, dcfg.people_seed)[-1]
    cache = ev / "checkpoints" / "cloth" / "run"
    bodies, shirt, _ = simulated_tshirt(body, newcomer, "run", 2, dcfg.motion, cache, progress=False)
    assert torch.equal(drawn[1]["tshirt"], shirt)  # the running video's T-shirt (after the radial views)
    skinned = tshirt(body).vertices(bodies, body.faces)
    assert float((shirt - skinned).norm(dim=-1).mean()) > 5e-4  # not the skinned T-shirt again


def test_dataset_tshirt_errors(tmp_path):
    runner = CliRunner()
    r = runner.invoke(app, ["dataset", "tshirt", "--simulate", "--out", str(tmp_path / "d")])
    assert r.exit_code == 2 and "--simulate needs --motion" in r.output
    r = runner.invoke(app, ["dataset", "tshirt", "--motion", "dance", "--out", str(tmp_path / "d")])
    assert r.exit_code == 2 and "must be one of walk, run, running, walking, got 'dance'" in r.output
    out = str(tmp_path / "a")
    r = runner.invoke(app, ["attack", "tshirt", "--test-dataset", str(tmp_path), "--out", out])
    assert r.exit_code == 2 and "not a finished dressed-people dataset" in r.output
