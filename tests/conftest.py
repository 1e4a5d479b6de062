"""Headless SDL, so that render_mode="human" (pygame) can be exercised on CI machines."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")

# CI runs hypothesis with a fixed seed so that a submission's verdict does not depend on luck;
# local runs keep exploring new examples.
if os.environ.get("CI"):
    from hypothesis import settings

    settings.register_profile("ci", derandomize=True)
    settings.load_profile("ci")
