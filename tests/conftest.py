"""Headless SDL, so that render_mode="human" (pygame) can be exercised on CI machines; SB3's
default logger folder inside each test's tmp_path."""

import os

import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

# torch (through RLlib, here and in the Ray workers, which inherit the environment) makes a
# "torchinductor_<user>" cache in the system's temp directory; keep it in a folder of the run's own.
if "TORCHINDUCTOR_CACHE_DIR" not in os.environ:
    import atexit
    import shutil
    import tempfile

    _torch_cache = tempfile.mkdtemp(prefix="safemerge-tests-torch-")
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = _torch_cache
    atexit.register(shutil.rmtree, _torch_cache, ignore_errors=True)

# CI runs hypothesis with a fixed seed so that a submission's verdict does not depend on luck;
# local runs keep exploring new examples.
if os.environ.get("CI"):
    from hypothesis import settings

    settings.register_profile("ci", derandomize=True)
    settings.load_profile("ci")


@pytest.fixture(autouse=True)
def _sb3_logs_in_tmp_path(tmp_path, monkeypatch):
    # A model without a logger of its own makes an "SB3-<date>" folder in the system's temp
    # directory on its first learn(); SB3_LOGDIR keeps it in the test's tmp_path.
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3-log"))
