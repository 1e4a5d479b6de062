"""The main job's smoke version end to end: the adaptive filter keeps every policy collision-free,
and without a filter the random policy collides."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[1]


def test_main_job_quick(tmp_path):
    cmd = [sys.executable, "-m", "training.main_job", "--quick", "--no-progress", "--out", str(tmp_path)]
    subprocess.run(cmd, cwd=ROOT, check=True, timeout=900)
    rows = json.loads((tmp_path / "eval" / "eval.json").read_text())
    cell = {(r["policy"], r["filter"]): r for r in rows}
    policies = {r["policy"] for r in rows}
    assert policies == {"random", "constant", "gap", "ppo_adaptive", "ppo_none"}
    for policy in policies:
        assert cell[(policy, "adaptive")]["collision_rate"] == 0.0, policy
    assert cell[("random", "none")]["collision_rate"] > 0.0
    for run in ("ppo_adaptive", "ppo_none"):
        t = json.loads((tmp_path / run / "config.json").read_text())["timings"]
        assert t["env_s"] + t["learn_s"] == pytest.approx(t["wall_s"])
        assert (tmp_path / run / "model.zip").exists()
    assert (tmp_path / "eval" / "bars.png").exists() and (tmp_path / "eval" / "example.png").exists()
