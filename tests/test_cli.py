"""The `safemerge` command: demo, render and bench."""

import inspect
import json
import subprocess
import sys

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


def test_the_gif_key_names_the_renderers_colours(tmp_path):
    # Every colour the key explains is one the Rust renderer draws (the ego blue while the filter
    # lets u_bar through, orange while it modifies it; the others; the merge zone's tick), and
    # every frame of a GIF carries the key.
    pytest.importorskip("PIL.Image")
    import gymnasium as gym

    from safemerge.render import EGO_COLOURS, KEY, OTHERS_COLOUR, TICK_COLOUR, overlay

    blue, orange, _red = EGO_COLOURS.values()
    wanted = {blue, orange, OTHERS_COLOUR, TICK_COLOUR}
    seen = set()
    # Seed 1 under full throttle: the filter lets u_bar through, then steps in (at step 21).
    env = gym.make("SafeMerge-v0", filter="adaptive", render_mode="rgb_array")
    env.reset(seed=1)
    for _ in range(60):
        frame = env.render()
        seen |= {c for c in wanted if (frame == c).all(axis=-1).any()}
        *_, term, trunc, _ = env.step(np.ones(1, np.float32))
        if term or trunc:
            break
    assert seen == wanted, wanted - seen
    keyed = np.asarray(overlay(frame, ["t"]))
    bare = np.asarray(overlay(frame, ["t"], key=False))
    h, w, _ = frame.shape
    assert (keyed[h // 2 :, w // 2 :] != bare[h // 2 :, w // 2 :]).any()  # the key, bottom right
    assert (keyed[: h // 2] == bare[: h // 2]).all()
    assert len(KEY) == 6 and all(label for label, _ in KEY)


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


# A stand-in for EnvPool: on import it does what EnvPool 1.2 does (envpool/jumanji's
# configure_matplotlib): an unset MPLCONFIGDIR becomes <temp dir>/envpool-jumanji-matplotlib,
# created there.
_FAKE_ENVPOOL = """
import os, tempfile
if "MPLCONFIGDIR" not in os.environ:
    folder = os.path.join(tempfile.gettempdir(), "envpool-jumanji-matplotlib")
    os.makedirs(folder, exist_ok=True)
    os.environ["MPLCONFIGDIR"] = folder

class _Env:
    class spec:
        class config:
            policy_frequency = 1
    def reset(self):
        pass
    def step(self, action):
        pass

def make_gymnasium(name, num_envs, seed):
    return _Env()
"""


def test_bench_leaves_nothing_in_the_temp_dir(tmp_path, monkeypatch):
    import os
    import shutil
    import sys
    import tempfile

    from safemerge.bench import envpool_rows

    (tmp_path / "envpool.py").write_text(_FAKE_ENVPOOL)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "envpool", raising=False)
    monkeypatch.delenv("MPLCONFIGDIR", raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))  # matplotlib's default config folder, here
    temp = tempfile.gettempdir()
    before = set(os.listdir(temp))
    try:
        rows, _ = envpool_rows()
        assert rows and "MPLCONFIGDIR" not in os.environ
        assert (tmp_path / "config" / "matplotlib").is_dir()
        new = set(os.listdir(temp)) - before
        assert not new, f"left in {temp}: {sorted(new)}"
    finally:
        monkeypatch.delitem(sys.modules, "envpool", raising=False)
        shutil.rmtree(os.path.join(temp, "envpool-jumanji-matplotlib"), ignore_errors=True)


def test_bench_profile_dictinfo_and_info_cost_commands(capsys):
    import re

    from safemerge.bench import dictinfo, info_cost, profile

    # The info keys asked for do not change the step: the same rewards, so the same checksum.
    profile(["300", "1500", "adaptive"])
    profile(["300", "1500", "adaptive", ","])
    out = capsys.readouterr().out.splitlines()
    sums = [re.search(r"checksum (-?[0-9.]+)", line).group(1) for line in out]
    assert len(sums) == 2 and sums[0] == sums[1], out
    assert "info_keys=None" in out[0] and "info_keys=()" in out[1]
    dictinfo(["0.01", "1"])
    rows = [line.split("|")[1:-1] for line in capsys.readouterr().out.splitlines()[2:]]
    assert [(r[0].strip(), r[1].strip()) for r in rows] == [
        (n, keys) for n in ("1", "16", "256") for keys in ("all", "cost, collision, success, filter_active")
    ]
    for r in rows:
        plain, wrapped, ratio = (float(c.replace(",", "")) for c in r[2:])
        assert plain > 0 and wrapped > 0 and ratio == pytest.approx(wrapped / plain, abs=0.05 + 0.01 * ratio)
    # info-cost (once training/rllib_info_cost.py): one line per round and N, interleaved.
    info_cost(["0.01", "2", "4", "16"])
    lines = capsys.readouterr().out.splitlines()
    assert [re.match(r"run (\d) N=(\d+): ", line).groups() for line in lines] == [("1", "4"), ("1", "16"), ("2", "4"), ("2", "16")], lines
    assert all("with DictInfoToList" in line and line.endswith("µs per env step") for line in lines)


def test_render_loads_a_trained_model_by_its_algorithm(tmp_path):
    pytest.importorskip("PIL.Image")
    from stable_baselines3 import PPO, SAC

    from safemerge.sb3 import load_model, make_vec_env

    for cls, kw in ((PPO, {"n_steps": 16, "batch_size": 16}), (SAC, {"learning_starts": 0})):
        path = tmp_path / f"{cls.__name__}.zip"
        cls("MlpPolicy", make_vec_env(1, seed=0), seed=0, device="cpu", **kw).learn(16).save(path)
        assert type(load_model(path)) is cls
        assert main(["render", "--policy", str(path), "--steps", "3", "--out", str(tmp_path / f"{cls.__name__}.gif")]) == 0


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


# --- the newcomer's path (issue 14) ---------------------------------------------------------

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _option_entries(help_text: str) -> dict:
    """The options section of an argparse help text: {'--flag': 'its help, joined'}."""
    entries, current = {}, None
    section = help_text.split("options:", 1)[1]
    for line in section.splitlines():
        if line.startswith("  -"):
            flag, _, rest = line.strip().partition("  ")
            current = flag.split(",")[-1].split()[0]
            entries[current] = rest.strip()
        elif line.startswith("   ") and current is not None:
            entries[current] += " " + line.strip()
        elif line.strip():
            current = None  # another section
    return entries


def _help(main_fn, argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        main_fn(argv)
    assert e.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize(
    "command",
    [
        "demo", "render", "bench", "serve", "experiment", "training.train", "training.evaluate", "training.main_job",
        "training.train_rllib", "training.safety_study", "training.envelope_curve",
    ],
)
def test_help_shows_every_options_default_and_choices(command, capsys, monkeypatch):
    if command.startswith("training."):
        if command in ("training.train", "training.main_job"):
            pytest.importorskip("stable_baselines3")
        import importlib

        monkeypatch.syspath_prepend(str(ROOT))
        text = _help(importlib.import_module(command).main, ["--help"], capsys)
    else:
        text = _help(main, [command, "--help"], capsys)
    entries = _option_entries(text)
    assert len(entries) >= 4, text
    for flag, help_text in entries.items():
        if flag == "--help":
            continue
        # "(default:" with its colon: evaluate's --scenario lists "(default, random, ...)" and states no default.
        assert "(default:" in help_text, f"{command} {flag}: {help_text!r}"
    if command in ("render", "training.train", "training.evaluate"):
        assert "{none,fixed,paper,adaptive,backup}" in text  # accepted values of --filter(s)


@pytest.mark.parametrize("module", ["training.train_rllib", "training.evaluate"])
def test_rllib_programs_need_no_stable_baselines3(module):
    # `pip install '.[rllib]'` brings no SB3: train_rllib (and evaluate, which loads RLlib
    # checkpoints) must not import it. Blocked here as if it were not installed.
    code = (
        "import runpy, sys; sys.modules['stable_baselines3'] = None; "
        f"sys.argv = [{module!r}, '--help']; runpy.run_module({module!r}, run_name='__main__')"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage:") and "(default:" in done.stdout, done.stdout


def test_train_and_train_rllib_default_to_the_same_torch_threads(monkeypatch):
    pytest.importorskip("stable_baselines3")
    monkeypatch.syspath_prepend(str(ROOT))
    from training import train, train_rllib

    assert train_rllib.THREADS == train.THREADS == 1
    assert inspect.signature(train_rllib.train).parameters["threads"].default == train.THREADS


def test_option_entries_parser_sees_a_missing_default():
    # The parser of the test above can fail: an option without a default in its help is found.
    text = "usage: x\n\noptions:\n  -h, --help  show\n  --a A       an a (default: 1)\n  --b B       a b\n              on two lines\n"
    assert _option_entries(text) == {"--help": "show", "--a": "an a (default: 1)", "--b": "a b on two lines"}


def test_unknown_scenario_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["demo", "--scenario", "nosuch"])
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == ""  # no table header before the error
    assert err.count("\n") == 1 and "nosuch" in err and "`scenario`" in err and "default" in err, err


def test_unknown_env_id_is_refused_by_name(capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        main(["render", "--env", "NoSuch-v0", "--out", str(tmp_path / "ep.gif")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--env" in err and "NoSuch-v0" in err and "SafeMerge-v0" in err, err
    assert not (tmp_path / "ep.gif").exists()


def test_render_without_pillow_names_the_extra_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(__import__("sys").modules, "PIL", None)
    monkeypatch.setitem(__import__("sys").modules, "PIL.Image", None)
    with pytest.raises(SystemExit) as e:
        main(["render", "--steps", "3", "--out", str(tmp_path / "sub" / "ep.gif")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "pip install 'safemerge[render]'" in err, err
    assert list(tmp_path.iterdir()) == []


def test_experiment_without_matplotlib_names_the_extra_before_any_work(tmp_path, capsys, monkeypatch):
    sys_modules = __import__("sys").modules
    for name in [m for m in sys_modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys_modules, name)
    monkeypatch.setitem(sys_modules, "matplotlib", None)
    with pytest.raises(SystemExit) as e:
        main(["experiment", "fixed_vs_adaptive", "--out", str(tmp_path / "figs")])
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and "pip install 'safemerge[plot]'" in err, (out, err)  # no table printed first
    assert not (tmp_path / "figs").exists()
    # The tables alone need no matplotlib.
    assert main(["experiment", "fixed_vs_adaptive", "--out", ""]) == 0


def test_a_second_render_refuses_without_force_and_keeps_the_first(tmp_path, capsys):
    pytest.importorskip("PIL.Image")
    out = tmp_path / "ep.gif"
    assert main(["render", "--steps", "5", "--seed", "1", "--out", str(out)]) == 0
    first = out.read_bytes()
    with pytest.raises(SystemExit) as e:
        main(["render", "--steps", "8", "--seed", "2", "--out", str(out)])
    assert e.value.code == 2
    assert "--force" in capsys.readouterr().err and out.read_bytes() == first
    assert main(["render", "--steps", "8", "--seed", "2", "--out", str(out), "--force"]) == 0
    assert out.read_bytes() != first


def test_a_second_experiment_refuses_without_force_and_keeps_the_first(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    argv = ["experiment", "validity", "--trials", "5", "--sample", "2", "--out", str(tmp_path)]
    assert main(argv) == 0
    fig = tmp_path / "validity.png"
    first, mtime = fig.read_bytes(), fig.stat().st_mtime_ns
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and str(fig) in err and "--force" in err, err  # refused before the study ran
    assert fig.read_bytes() == first and fig.stat().st_mtime_ns == mtime
    assert main([*argv, "--force"]) == 0 and fig.stat().st_mtime_ns != mtime


def test_a_second_lookahead_experiment_refuses_without_force_and_keeps_the_first(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    argv = ["experiment", "lookahead", "--trials", "4", "--chunk", "4", "--squeezes", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    result = tmp_path / "lookahead.json"
    first = result.read_text()
    assert json.loads(first)["args"] == {"episodes": 4, "seed": 10000, "chunk": 4, "squeezes": 1, "out": str(tmp_path), "force": False}
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main([*argv, "--seed", "7"])
    assert e.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and "lookahead.json" in err and "--force" in err, err
    assert result.read_text() == first
    assert main([*argv, "--seed", "7", "--force"]) == 0 and result.read_text() != first


def test_ray_runs_check_their_outputs_and_models_before_they_connect(tmp_path, capsys, monkeypatch):
    # evaluate --ray and experiment --ray refuse an earlier output (and evaluate a bad model)
    # before they connect to Ray: here a connection fails the test, and no Ray is started.
    pytest.importorskip("matplotlib")
    import safemerge.scale

    def no_ray(*args, **kwargs):
        raise AssertionError("connected to Ray before the preflight")

    monkeypatch.setattr(safemerge.scale, "connect", no_ray)
    monkeypatch.syspath_prepend(str(ROOT))
    from training import evaluate

    (tmp_path / "eval.json").write_text("[]")
    base = ["--episodes", "2", "--policies", "constant", "--filters", "none", "--ray"]
    for argv, why in (
        ([*base, "--out", str(tmp_path)], "eval.json"),
        ([*base, "--models", str(tmp_path / "nowhere.zip"), "--out", str(tmp_path / "new"), "--force"], "invalid policy"),
    ):
        with pytest.raises(SystemExit) as e:
            evaluate.main(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert why in err, err
    (tmp_path / "validity.png").write_bytes(b"")
    with pytest.raises(SystemExit) as e:
        main(["experiment", "validity", "--trials", "4", "--out", str(tmp_path), "--ray"])
    assert e.value.code == 2 and "validity.png" in capsys.readouterr().err


def test_an_unknown_experiment_is_named_as_the_experiment(capsys):
    with pytest.raises(SystemExit) as e:
        main(["experiment", "nosuch"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "argument experiment: invalid choice: 'nosuch'" in err and "'lookahead'" in err, err


def test_experiment_writes_into_runs_experiments_by_default(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    monkeypatch.chdir(tmp_path)
    assert main(["experiment", "fixed_vs_adaptive"]) == 0
    assert [p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.png")] == ["runs/experiments/fixed_vs_adaptive.png"]


def test_render_runs_a_model_with_its_training_keywords(tmp_path, capsys, monkeypatch):
    # A model trained with --action accel_alpha acts with 2 components: render builds its env
    # from the run's config.json, given the run folder or its model.zip.
    pytest.importorskip("PIL.Image")
    pytest.importorskip("stable_baselines3")
    monkeypatch.syspath_prepend(str(ROOT))
    import gymnasium as gym

    from training.train import train

    run = train("ppo", "adaptive", action="accel_alpha", alpha=0.5, timesteps=256, n_envs=2, out=tmp_path / "run", progress_bar=False)
    made = []
    real_make = gym.make
    monkeypatch.setattr(gym, "make", lambda *a, **kw: made.append(kw) or real_make(*a, **kw))
    for policy in (tmp_path / "run", run["model"]):
        assert main(["render", "--policy", str(policy), "--steps", "4", "--out", str(tmp_path / "ep.gif"), "--force"]) == 0
    assert all(kw["action"] == "accel_alpha" and kw["alpha"] == 0.5 and kw["filter"] == "adaptive" for kw in made), made
    # Without its config.json, the same model meets the default env: refused with both shapes named.
    bare = tmp_path / "bare.zip"
    bare.write_bytes((tmp_path / "run" / "model.zip").read_bytes())
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        main(["render", "--policy", str(bare), "--out", str(tmp_path / "bare.gif")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "`policy`" in err and "(2,)" in err and "(1,)" in err and "config.json" in err, err
    assert not (tmp_path / "bare.gif").exists()
