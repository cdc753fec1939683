"""Sweeps on a local Ray cluster of 2 workers give the same files as in process: people dataset shards, the
poster study, the T-shirt losses; and a worker's errors come back as one line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from invisible._checks import InvisibleError
from invisible.sweeps import SweepError, run_jobs

pytestmark = pytest.mark.ray


@pytest.fixture(scope="module")
def ray_cluster():
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_jobs_give_the_same_results_and_worker_errors_are_one_line(ray_cluster):
    from invisible.data.images import parse_size

    jobs = [{"text": "16x32"}, {"text": "368x432"}, {"text": "20x17"}]
    here = run_jobs(parse_size, jobs)
    lines: list[str] = []
    there = run_jobs(parse_size, jobs, ray="auto", names=["a", "b", "c"], log=lines.append)
    assert here == there == [(16, 32), (368, 432), (20, 17)]
    assert len(lines) == 3 and all("done on Ray" in x for x in lines)
    with pytest.raises(InvisibleError, match=r"size '12x': expected HEIGHTxWIDTH"):
        run_jobs(parse_size, [{"text": "12x"}], ray="auto")
    with pytest.raises(SweepError, match=r"^bad failed on a Ray worker: .*Expecting"):
        run_jobs(json.loads, [{"s": "{"}], ray="auto", names=["bad"])


def _files(root: Path, sub: str) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((root / sub).iterdir())}


def test_people_shards_on_ray_match_in_process(ray_cluster, tmp_path):
    from invisible.data.people import PeopleDatasetConfig, create_people_dataset

    cfg = PeopleDatasetConfig(image_size=(64, 64), seed=7)
    a = create_people_dataset(tmp_path / "here", 2, cfg, progress=False)
    b = create_people_dataset(tmp_path / "ray", 2, cfg, progress=False, ray="auto", shards=2)
    assert (a.rendered, b.rendered) == (2, 2) and a.train == b.train and a.test == b.test
    for sub in ("images", "masks", "labels"):
        assert _files(a.root, sub) == _files(b.root, sub), sub
    for name in _files(a.root, "meta"):
        ma, mb = (json.loads((r / "meta" / name).read_text()) for r in (a.root, b.root))
        ma.pop("render_seconds"), mb.pop("render_seconds")
        assert ma == mb
    assert (a.root / "split.json").read_text() == (b.root / "split.json").read_text()
    # extending on Ray renders only the new samples
    c = create_people_dataset(tmp_path / "ray", 3, cfg, progress=False, ray="auto")
    assert (c.rendered, c.skipped) == (1, 2)


@pytest.mark.mitsuba
def test_poster_study_on_ray_matches_in_process(ray_cluster, tmp_path, mobilenet):
    from _tiny_poster import VARIANT, make_tiny_poster_datasets

    from invisible.data.poster_geometry import CameraSettings
    from invisible.experiments.poster_runs import run_poster_study, setup_name, study_setups

    data = make_tiny_poster_datasets(tmp_path / "data", CameraSettings(width=96, height=80), (24, 16))
    kw = {"variants": [VARIANT], "steps": 1, "batch_size": 2, "lr": 8.0}
    here = run_poster_study(mobilenet, data, tmp_path / "here", progress=False, **kw)
    there = run_poster_study(None, data, tmp_path / "ray", ray="auto", model_name="mobilenet_thin", **kw)
    assert here["count"] == there["count"] == 4
    for s in study_setups([VARIANT]):
        ra, rb = tmp_path / "here" / setup_name(s), tmp_path / "ray" / setup_name(s)
        np.testing.assert_allclose(np.load(rb / "artifacts" / "texture.npy"),
                                   np.load(ra / "artifacts" / "texture.npy"), rtol=0, atol=1e-4)
        ma, mb = (json.loads((r / "metrics.json").read_text()) for r in (ra, rb))
        assert ma["summary"] == mb["summary"] and ma["attack"]["loss"] == pytest.approx(mb["attack"]["loss"])
        ca, cb = (yaml.safe_load((r / "config.yaml").read_text()) for r in (ra, rb))
        assert ca == cb


def test_tshirt_losses_on_ray_match_in_process(ray_cluster, tmp_path):
    """The three losses as one sweep, each into OUT/LOSS, on the one dataset: Ray gives the same textures."""
    from _tiny_dressed import tiny_dressed_set

    from invisible.experiments.tshirt_runs import attack_tshirt_command

    kw = {"dataset": tiny_dressed_set(), "samples": None, "size": None, "loss": "l2,l2_laplacian,kl",
          "garments": "tshirt", "epochs": 1, "batch_size": 3, "lr": 0.05, "texture_size": 16, "tv": 0.0,
          "nps": 0.0, "light_jitter": 0.2, "colour_jitter": 0.1, "seed": 0, "data_seed": 0,
          "checkpoint_every": 0}
    here = attack_tshirt_command(out=tmp_path / "here", **kw)["runs"]
    there = attack_tshirt_command(out=tmp_path / "ray", ray="auto", **kw)["runs"]
    assert list(here) == list(there) == ["l2", "l2_laplacian", "kl"]
    for loss in here:
        ta, tb = (np.load(tmp_path / r / loss / "artifacts" / "texture.npy") for r in ("here", "ray"))
        np.testing.assert_allclose(tb, ta, rtol=0, atol=1e-5)
        assert here[loss]["attack"]["steps"] == there[loss]["attack"]["steps"] == 3
        ma, mb = (json.loads((tmp_path / r / loss / "metrics.json").read_text()) for r in ("here", "ray"))
        assert ma["test"] == mb["test"] and ma["train"] == mb["train"]  # NaN (no clean pose) written as null
        assert yaml.safe_load((tmp_path / "ray" / loss / "config.yaml").read_text())["loss"] == loss
