"""The `safemerge` command: demo, render and bench."""

import numpy as np
import pytest

from safemerge import _core
from safemerge.cli import main


def test_demo_prints_every_mode(capsys):
    assert main(["demo", "--steps", "300"]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines() if line.split() and line.split()[0] in _core.FILTER_MODES}
    assert list(rows) == list(_core.FILTER_MODES)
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
    # A smoke run of the command: every row printed with a positive median and a spread around
    # it (speed is never asserted).
    assert main(["bench", "--seconds", "0.01", "--repeats", "2"]) == 0
    cells = [[c.strip() for c in line.split("|")[1:-1]] for line in capsys.readouterr().out.splitlines() if line.startswith("|")]
    rows = [c for c in cells if "steps/s" in c[0] or "calls/s" in c[0]]
    assert sum("vector env steps/s" in c[0] for c in rows) == 12  # adaptive, backup, none x 4 sizes
    assert sum(c[0].startswith("core BatchEnv") for c in rows) == 6  # the same 3 filters x 2 sizes
    assert any("mode backup" in c[0] for c in rows)
    assert any(c[0].startswith("ratio vector env / core BatchEnv") for c in cells)
    number = lambda text: float(text.replace(",", ""))
    for label, median, spread in cells:
        lo, hi = (number(x) for x in spread.split("-"))
        assert 0 < lo <= number(median) <= hi or label.startswith("ratio"), label


def test_render_loads_a_trained_model_by_its_algorithm(tmp_path):
    pytest.importorskip("PIL.Image")
    from stable_baselines3 import PPO, SAC

    from safemerge.sb3 import load_model, make_vec_env

    for cls, kw in ((PPO, {"n_steps": 16, "batch_size": 16}), (SAC, {"learning_starts": 0})):
        path = tmp_path / f"{cls.__name__}.zip"
        cls("MlpPolicy", make_vec_env(1, seed=0), seed=0, device="cpu", **kw).learn(16).save(path)
        assert type(load_model(path)) is cls
        assert main(["render", "--policy", str(path), "--steps", "3", "--out", str(tmp_path / "ep.gif")]) == 0


@pytest.mark.parametrize("content, why", [(b"not a zip", "not a saved SB3 model"), (None, "no model file")])
def test_render_refuses_a_bad_model_file_by_name(tmp_path, capsys, content, why):
    path = tmp_path / "model.zip"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(SystemExit):
        main(["render", "--policy", str(path), "--out", str(tmp_path / "ep.gif")])
    err = capsys.readouterr().err
    assert "`policy`" in err and why in err and str(path) in err, err


def test_option_choices_are_the_cores_names(capsys):
    # Every mode the core knows is accepted, and a name it does not know is refused with the core's list.
    for mode in _core.FILTER_MODES:
        assert main(["experiment", "validity", "--trials", "2", "--mode", mode, "--out", ""]) == 0
    capsys.readouterr()
    for argv, names in (
        (["render", "--filter", "magic"], _core.FILTER_MODES),
        (["experiment", "validity", "--mode", "magic"], _core.FILTER_MODES),
        (["experiment", "validity", "--chance", "magic"], _core.CHANCE_MODES),
    ):
        with pytest.raises(SystemExit):
            main(argv)
        err = capsys.readouterr().err
        assert "invalid choice: 'magic'" in err and all(repr(m) in err for m in names), err
