"""The `render_mode="human"` window (pygame, an optional dependency: pip install safemerge[render])."""

from __future__ import annotations

import numpy as np


def show(window, frame: np.ndarray, fps: int):
    try:
        import pygame
    except ImportError as e:  # pragma: no cover - depends on the optional extra
        raise ImportError("render_mode='human' needs pygame: pip install 'safemerge[render]'") from e
    h, w, _ = frame.shape
    if window is None:
        pygame.init()
        pygame.display.init()
        window = {"screen": pygame.display.set_mode((w, h)), "clock": pygame.time.Clock()}
        pygame.display.set_caption("safemerge")
    surface = pygame.surfarray.make_surface(np.transpose(frame, (1, 0, 2)))
    window["screen"].blit(surface, (0, 0))
    pygame.event.pump()
    pygame.display.flip()
    window["clock"].tick(fps)
    return window


def close(window) -> None:
    import pygame

    pygame.display.quit()
    pygame.quit()
