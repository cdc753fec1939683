"""Run folders: layout, atomic writes, resume with the same config, refusal of a different one."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from invisible.runs import RunConfigError, RunFolder, atomic_write_text


def test_layout_and_writes(tmp_path):
    run = RunFolder(tmp_path / "r", {"a": 1, "path": tmp_path, "t": (1, 2), "x": math.nan})
    for sub in ("figures", "artifacts", "checkpoints"):
        assert (run.root / sub).is_dir()
    assert yaml.safe_load((run.root / "config.yaml").read_text()) == {"a": 1, "path": str(tmp_path),
                                                                      "t": [1, 2], "x": None}
    run.write_json("metrics.json", {"v": np.float32(0.5), "nan": math.nan})
    assert json.loads((run.root / "metrics.json").read_text()) == {"v": 0.5, "nan": None}
    run.write_csv("metrics.csv", [{"a": 1}, {"a": 2, "b": 3}])
    assert (run.root / "metrics.csv").read_text().splitlines() == ["a,b", "1,", "2,3"]
    run.save_npy("x.npy", np.arange(3))
    assert np.load(run.artifacts / "x.npy").tolist() == [0, 1, 2]
    assert not [p for p in run.root.rglob("*") if ".tmp" in p.name]
    assert "started" in (run.root / "log.txt").read_text()


def test_resume_same_config_refuse_other(tmp_path):
    RunFolder(tmp_path, {"a": 1, "steps": 5, "nested": {"b": 2}})
    again = RunFolder(tmp_path, {"a": 1, "steps": 9, "nested": {"b": 2}}, resume_ignore=("steps",))
    assert again.resumed
    with pytest.raises(RunConfigError, match=r"nested.b: 2 before, 3 now"):
        RunFolder(tmp_path, {"a": 1, "steps": 5, "nested": {"b": 3}})


def test_keys_added_later_resume_old_folders_only_at_their_old_meaning(tmp_path):
    RunFolder(tmp_path, {"a": 1})  # a run from before the option "m" existed
    again = RunFolder(tmp_path, {"a": 1, "m": 0.0}, added_keys={"m": 0.0})
    assert again.resumed and yaml.safe_load((tmp_path / "config.yaml").read_text()) == {"a": 1, "m": 0.0}
    (tmp_path / "config.yaml").write_text("a: 1\n")
    with pytest.raises(RunConfigError, match=r"m: 0.0 before, 0.5 now"):
        RunFolder(tmp_path, {"a": 1, "m": 0.5}, added_keys={"m": 0.0})
    with pytest.raises(RunConfigError):  # without added_keys a missing key is a difference
        RunFolder(tmp_path, {"a": 1, "m": 0.0})


def test_atomic_write_replaces(tmp_path):
    p = atomic_write_text(tmp_path / "f.txt", "one")
    atomic_write_text(p, "two")
    assert p.read_text() == "two" and len(list(tmp_path.iterdir())) == 1
