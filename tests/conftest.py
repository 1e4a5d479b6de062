"""Headless SDL, so that render_mode="human" (pygame) can be exercised on CI machines."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
