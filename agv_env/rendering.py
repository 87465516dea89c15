"""Top-down rendering with pygame (imported here only, when a render mode is used).

The view follows the vehicle: the reference path, the trail driven so far, the body with its
steered front wheel, and a strip of heading and speed error over the last seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from agv_env import layout as L
from agv_env.params import VehicleParams

WIDTH, HEIGHT = 640, 520  # [px]
STRIP = 120  # error strip height [px]
VIEW_WIDTH = 60.0  # world width shown [m]
STRIP_SAMPLES = 400  # history shown in the strip [steps]


class Renderer:
    """Draws frames of one vehicle; ``mode`` is ``"rgb_array"`` or ``"human"``."""

    def __init__(self, params: VehicleParams, mode: str, fps: int) -> None:
        try:
            import pygame
        except ImportError as exc:  # pragma: no cover - pygame-ce is a dependency
            from gymnasium.error import DependencyNotInstalled

            raise DependencyNotInstalled("rendering needs pygame-ce: pip install pygame-ce") from exc
        self.pg = pygame
        self.mode = mode
        self.fps = fps
        self.params = params
        pygame.font.init()
        self.font = pygame.font.Font(None, 18)
        self.surface = pygame.Surface((WIDTH, HEIGHT))
        self.window: Any = None
        self.clock: Any = None
        if mode == "human":
            pygame.display.init()
            self.window = pygame.display.set_mode((WIDTH, HEIGHT))
            pygame.display.set_caption("agv_env")
            self.clock = pygame.time.Clock()

    def _to_px(self, xy: np.ndarray, centre: tuple[float, float]) -> np.ndarray:
        scale = WIDTH / VIEW_WIDTH
        view_h = HEIGHT - STRIP
        px = (xy[..., 0] - centre[0]) * scale + WIDTH / 2
        py = view_h / 2 - (xy[..., 1] - centre[1]) * scale
        return np.stack([px, py], axis=-1)

    def draw(self, state: np.ndarray, trail: Sequence[tuple[float, ...]], reference: np.ndarray) -> np.ndarray | None:
        """A frame of the vehicle in ``state`` on ``reference`` (its table, (K, N_REF))."""
        pg = self.pg
        surf = self.surface
        surf.fill((245, 245, 240))
        x, y, psi, delta = (float(state[L.S_X]), float(state[L.S_Y]), float(state[L.S_PSI]),
                            float(state[L.S_DELTA]))
        centre = (x, y)
        pts = self._to_px(reference[:, [L.R_X, L.R_Y]], centre)
        near = np.all(np.abs(pts - [WIDTH / 2, (HEIGHT - STRIP) / 2]) < 2 * WIDTH, axis=1)
        if near.sum() > 1:
            pg.draw.lines(surf, (120, 120, 200), False, pts[near].tolist(), 2)
        if len(trail) > 1:
            tr = self._to_px(np.array([t[:2] for t in trail[-2000:]]), centre)
            pg.draw.lines(surf, (220, 120, 40), False, tr.tolist(), 2)
        self._draw_vehicle(surf, x, y, psi, delta, centre)
        self._draw_strip(surf, trail)
        if self.mode == "human":
            pg.event.pump()
            self.window.blit(surf, (0, 0))
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(np.array(pg.surfarray.pixels3d(surf)), (1, 0, 2)).copy()

    def _draw_vehicle(self, surf: Any, x: float, y: float, psi: float, delta: float,
                      centre: tuple[float, float]) -> None:
        p = self.params
        c, s = math.cos(psi), math.sin(psi)
        half_w = p.width / 2
        body = [(p.lf + 0.8, half_w), (p.lf + 0.8, -half_w), (-p.lr - 0.8, -half_w), (-p.lr - 0.8, half_w)]
        world = np.array([(x + bx * c - by * s, y + bx * s + by * c) for bx, by in body])
        self.pg.draw.polygon(surf, (40, 90, 160), self._to_px(world, centre).tolist())
        wheel = 0.35  # half length of a drawn wheel [m]
        for ax, steer in ((p.lf, delta), (-p.lr, 0.0)):
            cx, cy = x + ax * c, y + ax * s
            cw, sw = math.cos(psi + steer), math.sin(psi + steer)
            seg = np.array([(cx - wheel * cw, cy - wheel * sw), (cx + wheel * cw, cy + wheel * sw)])
            start, end = self._to_px(seg, centre).tolist()
            self.pg.draw.line(surf, (20, 20, 20), start, end, 5)

    def _draw_strip(self, surf: Any, trail: Sequence[tuple[float, ...]]) -> None:
        pg = self.pg
        top = HEIGHT - STRIP
        pg.draw.rect(surf, (255, 255, 255), (0, top, WIDTH, STRIP))
        pg.draw.line(surf, (180, 180, 180), (0, top + STRIP // 2), (WIDTH, top + STRIP // 2), 1)
        hist = np.array([t[2:4] for t in trail[-STRIP_SAMPLES:]]) if trail else np.zeros((0, 2))
        scales = ((0.2, (200, 40, 40), "heading error (+-0.2 rad)"), (2.0, (40, 140, 40), "speed error (+-2 m/s)"))
        for k, (scale, colour, label) in enumerate(scales):
            if len(hist) > 1:
                xs = np.linspace(0, WIDTH * len(hist) / STRIP_SAMPLES, len(hist))
                ys = top + STRIP / 2 - np.clip(hist[:, k] / scale, -1, 1) * (STRIP / 2 - 4)
                pg.draw.lines(surf, colour, False, np.stack([xs, ys], 1).tolist(), 2)
            surf.blit(self.font.render(label, True, colour), (6 + 220 * k, top + 4))

    def close(self) -> None:
        if self.window is not None:
            self.pg.display.quit()
            self.window = None
