"""The `safemerge` command: demo, render and bench."""

import numpy as np
import pytest

from safemerge.cli import main


def test_demo_prints_every_mode(capsys):
    assert main(["demo", "--steps", "300"]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.split() and line.split()[0] in ("none", "fixed", "paper", "adaptive")}
    assert set(rows) == {"none", "fixed", "paper", "adaptive"}
    assert rows["none"][2] == "True" and rows["adaptive"][2] == "False"  # collision column


def test_render_writes_an_animated_gif(tmp_path):
    PIL = pytest.importorskip("PIL.Image")
    out = tmp_path / "ep.gif"
    assert main(["render", "--steps", "15", "--seed", "2", "--out", str(out)]) == 0
    with PIL.open(out) as im:
        assert im.n_frames >= 2
        im.seek(1)
        frame = np.asarray(im.convert("RGB"))
        assert frame.ndim == 3 and frame.shape[2] == 3


def test_bench_runs_every_measurement(capsys):
    # A smoke run of the command: every row printed with a positive rate (speed is never asserted).
    assert main(["bench", "--seconds", "0.01", "--repeats", "1"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if "steps/s" in line or "calls/s" in line]
    assert sum("vector env steps/s" in line for line in rows) == 8
    assert any(line.startswith("core BatchEnv") for line in rows)
    for line in rows:
        assert float(line.split()[-1].replace(",", "")) > 0, line
