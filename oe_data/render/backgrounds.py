"""Backgrounds for rendered text (plain, hard and held-out styles) and WCAG colour maths.

plain: solid colours; hard: paper, boards, gradients, noise, textures; held out: kraft, graph paper, cork, denim,
concrete, blueprint, bokeh.
"""

from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

# A background is either light (dark text goes on it) or dark (light text goes on it). The luminance
# bands leave room for a WCAG 4.5 contrast either way: light >= 0.30, dark <= 0.05 (relative luminance).
LIGHT = (0.30, 1.0)
DARK = (0.0, 0.05)


def to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB values in 0..255 -> linear-light values in 0..1 (IEC 61966-2-1)."""
    c = np.asarray(srgb, dtype=np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def to_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear-light values in 0..1 -> sRGB values in 0..255 (float)."""
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return 255.0 * np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


_WEIGHTS = np.array([0.2126, 0.7152, 0.0722])
_LINEAR_LUT = to_linear(np.arange(256))


def luminance(srgb: np.ndarray) -> np.ndarray:
    """WCAG relative luminance of sRGB colours (last axis RGB, 0..255)."""
    srgb = np.asarray(srgb)
    linear = _LINEAR_LUT[srgb] if srgb.dtype == np.uint8 else to_linear(srgb)
    return linear @ _WEIGHTS


def contrast_ratio(l1: np.ndarray | float, l2: np.ndarray | float) -> np.ndarray:
    """WCAG contrast ratio between two relative luminances (1..21, order-free)."""
    hi, lo = np.maximum(l1, l2), np.minimum(l1, l2)
    return (hi + 0.05) / (lo + 0.05)


def colour_with_luminance(rng: np.random.Generator, target: float, saturation: float = 1.0) -> np.ndarray:
    """A random hue with relative luminance `target`, as sRGB floats 0..255."""
    grey = rng.uniform(0.0, 1.0)
    return tinted(target, (1 - saturation) * grey + saturation * rng.uniform(0.0, 1.0, 3))


def tinted(target: float, hue: np.ndarray) -> np.ndarray:
    """The colour of linear-light direction `hue` with relative luminance `target`, as sRGB floats 0..255."""
    v = np.maximum(np.asarray(hue, np.float64), 1e-4)
    lum = float(v @ _WEIGHTS)
    # Luminance is linear in linear-light RGB: scale down towards black, or mix up towards white.
    v = v * (target / lum) if target <= lum else v + (1.0 - v) * (target - lum) / (1.0 - lum)
    return to_srgb(v)


def tone_colour(rng: np.random.Generator, tone: str, saturation: float = 1.0) -> np.ndarray:
    lo, hi = LIGHT if tone == "light" else DARK
    return colour_with_luminance(rng, float(rng.uniform(lo, hi)), saturation)


def _blend(c1: np.ndarray, c2: np.ndarray, field: np.ndarray) -> np.ndarray:
    """field (H, W) in 0..1 -> colours between c1 and c2 (H, W, 3) float32."""
    c1, c2 = np.asarray(c1, np.float32), np.asarray(c2, np.float32)
    return c1 + (c2 - c1) * field.astype(np.float32)[..., None]


def _smooth_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Value noise in 0..1: a coarse random grid upsampled with cubic interpolation."""
    grid = rng.uniform(0.0, 1.0, (cells, cells)).astype(np.float32)
    return np.clip(cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC), 0.0, 1.0)


def _fractal_noise(rng: np.random.Generator, size: int, octaves: int = 4) -> np.ndarray:
    out = np.zeros((size, size), np.float32)
    total = 0.0
    for o in range(octaves):
        weight = 0.5**o
        out += weight * _smooth_noise(rng, size, 3 * 2**o)
        total += weight
    out /= total
    return (out - out.min()) / max(float(out.max() - out.min()), 1e-6)


def _grain(rng: np.random.Generator, size: int, sigma: float) -> np.ndarray:
    return rng.standard_normal((size, size, 1), dtype=np.float32) * np.float32(sigma)


def _tone(rng: np.random.Generator, light: float) -> str:
    return "light" if rng.uniform() < light else "dark"


def solid(rng: np.random.Generator, size: int) -> np.ndarray:
    """One colour (returned as a (3,) colour; background() fills the image)."""
    return tone_colour(rng, _tone(rng, 0.75), rng.uniform(0.0, 0.8))


def paper(rng: np.random.Generator, size: int) -> np.ndarray:
    """Off-white paper with fibres, optional ruled lines and a margin line."""
    base = colour_with_luminance(rng, float(rng.uniform(0.70, 0.92)), rng.uniform(0.05, 0.25))
    base = np.maximum(base, base.max() * np.array([0.96, 0.93, 0.84]))  # warm tint
    img = _blend(base * 0.94, base, _fractal_noise(rng, size)) + _grain(rng, size, 3.0)
    if rng.uniform() < 0.7:
        spacing = int(rng.integers(22, 40))
        offset = int(rng.integers(0, spacing))
        line = np.array([150.0, 180.0, 225.0]) * rng.uniform(0.95, 1.05)
        for y in range(offset, size, spacing):
            img[y : y + 1] = 0.35 * img[y : y + 1] + 0.65 * line
        if rng.uniform() < 0.5:
            x = int(rng.integers(size // 10, size // 6))
            img[:, x : x + 2] = 0.4 * img[:, x : x + 2] + 0.6 * np.array([230.0, 130.0, 130.0])
    return img


def whiteboard(rng: np.random.Generator, size: int) -> np.ndarray:
    """Glossy white board: a soft glare, faint ghosts of erased marker."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    cx, cy, r = rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0), rng.uniform(0.3, 0.8)
    glare = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * r * r))
    img = _blend(np.array([208.0, 212.0, 215.0]), np.array([250.0, 250.0, 248.0]), glare)
    ghosts = np.clip(_fractal_noise(rng, size, 3) - 0.6, 0.0, 1.0) / 0.4
    ghost_colour = tone_colour(rng, "light", 0.6)
    img = img + (ghost_colour - img) * 0.25 * ghosts[..., None]
    return img + _grain(rng, size, 1.5)


def chalkboard(rng: np.random.Generator, size: int) -> np.ndarray:
    """Dark green/black board with chalk dust smudges."""
    base = colour_with_luminance(rng, float(rng.uniform(0.008, 0.025)), rng.uniform(0.2, 0.6))
    base = base * np.array([0.7, 1.0, 0.8])
    dust = _fractal_noise(rng, size) ** 2
    img = base + 22.0 * dust[..., None]
    return img + _grain(rng, size, 2.0)


def gradient(rng: np.random.Generator, size: int) -> np.ndarray:
    """Linear or radial gradient between two colours of one tone."""
    tone = _tone(rng, 0.7)
    c1, c2 = tone_colour(rng, tone), tone_colour(rng, tone)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if rng.uniform() < 0.6:
        angle = rng.uniform(0.0, 2 * np.pi)
        t = (xx - 0.5) * np.cos(angle) + (yy - 0.5) * np.sin(angle)
    else:
        cx, cy = rng.uniform(0.2, 0.8, 2)
        t = np.hypot(xx - cx, yy - cy)
    t = (t - t.min()) / max(float(t.max() - t.min()), 1e-6)
    return _blend(c1, c2, t)


def noise(rng: np.random.Generator, size: int) -> np.ndarray:
    """Cloudy multi-scale noise between two colours of one tone, with fine grain."""
    tone = _tone(rng, 0.7)
    c1, c2 = tone_colour(rng, tone), tone_colour(rng, tone)
    img = _blend(c1, c2, _fractal_noise(rng, size, int(rng.integers(3, 6))))
    return img + _grain(rng, size, 6.0 if tone == "light" else 1.5)


def wood(rng: np.random.Generator, size: int) -> np.ndarray:
    """Wood grain: warped sine rings in a brown (light or dark) tone."""
    tone = _tone(rng, 0.6)
    hue = np.array([1.0, rng.uniform(0.70, 0.80), rng.uniform(0.45, 0.60)])
    if tone == "light":
        c1, c2 = 200.0 * hue * rng.uniform(0.95, 1.2), 235.0 * hue * rng.uniform(1.0, 1.08)
    else:
        c1, c2 = 35.0 * hue, 58.0 * hue
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if rng.uniform() < 0.5:
        xx, yy = yy, xx
    warp = _fractal_noise(rng, size, 3) * rng.uniform(1.0, 3.0)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (yy * rng.uniform(8.0, 18.0) + warp))
    return _blend(np.minimum(c1, 255.0), np.minimum(c2, 255.0), rings**3) + _grain(rng, size, 2.0)


def canvas(rng: np.random.Generator, size: int) -> np.ndarray:
    """Woven fabric: crossed fine threads over a slowly varying colour."""
    tone = _tone(rng, 0.7)
    c1 = tone_colour(rng, tone, rng.uniform(0.1, 0.6))
    period = rng.uniform(3.0, 6.0)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    weave = 0.5 * (np.sin(2 * np.pi * xx / period) * np.sin(2 * np.pi * yy / period) + 1.0)
    shade = 0.88 + 0.12 * _fractal_noise(rng, size, 3)
    amount = 0.08 if tone == "light" else 0.25
    return c1 * (shade * (1.0 - amount + amount * weave))[..., None]


def _line_grid(size: int, spacing: int, offset: int, width: int = 1) -> np.ndarray:
    """(size, size) bool: horizontal and vertical lines every `spacing` pixels."""
    on = (np.arange(size) - offset) % spacing < width
    return on[:, None] | on[None, :]


def kraft(rng: np.random.Generator, size: int) -> np.ndarray:
    """Brown kraft paper or cardboard: long fibres along one axis, dark flecks."""
    base = tinted(float(rng.uniform(0.32, 0.5)), np.array([1.0, rng.uniform(0.62, 0.72), rng.uniform(0.3, 0.4)]))
    streak = cv2.resize(rng.uniform(0.0, 1.0, (size // 2, 6)).astype(np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
    if rng.uniform() < 0.5:
        streak = streak.T
    img = base * (0.93 + 0.1 * np.clip(streak, 0.0, 1.0))[..., None]
    flecks = rng.uniform(0.0, 1.0, (size, size)) < 0.004
    img[flecks] *= 0.8
    return img + _grain(rng, size, 2.5)


def graph_paper(rng: np.random.Generator, size: int) -> np.ndarray:
    """Engineering graph paper: a fine square grid with every fifth line heavier."""
    paper_colour = colour_with_luminance(rng, float(rng.uniform(0.78, 0.93)), rng.uniform(0.0, 0.15))
    line = colour_with_luminance(rng, float(rng.uniform(0.35, 0.5)), rng.uniform(0.4, 0.9))
    spacing, offset = int(rng.integers(10, 17)), int(rng.integers(0, 10))
    img = np.broadcast_to(paper_colour.astype(np.float32), (size, size, 3)).copy()
    img[_line_grid(size, spacing, offset)] = 0.55 * paper_colour + 0.45 * line
    img[_line_grid(size, 5 * spacing, offset, 2)] = line
    return img + _grain(rng, size, 1.5)


def cork(rng: np.random.Generator, size: int) -> np.ndarray:
    """Cork board: light brown granules of several sizes."""
    base = tinted(float(rng.uniform(0.36, 0.5)), np.array([1.0, rng.uniform(0.55, 0.65), rng.uniform(0.25, 0.35)]))
    granules = sum(w * _smooth_noise(rng, size, cells) for w, cells in ((0.5, size // 3), (0.3, size // 6), (0.2, size // 12)))
    return base * (0.9 + 0.2 * granules)[..., None] + _grain(rng, size, 3.0)


def denim(rng: np.random.Generator, size: int) -> np.ndarray:
    """Twill fabric (denim): diagonal ribs, dark indigo or washed-out light blue."""
    tone = _tone(rng, 0.4)
    hue = np.array([rng.uniform(0.05, 0.15), rng.uniform(0.15, 0.3), 1.0])
    c1 = tinted(float(rng.uniform(0.4, 0.6) if tone == "light" else rng.uniform(0.012, 0.04)), hue)
    period = rng.uniform(4.0, 7.0)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    ribs = 0.5 + 0.5 * np.sin(2 * np.pi * (xx + yy * rng.uniform(0.8, 1.2)) / period)
    threads = _smooth_noise(rng, size, size // 4)
    amount = 0.08 if tone == "light" else 0.3
    return c1 * (1.0 - amount + amount * (0.6 * ribs + 0.4 * threads))[..., None]


def concrete(rng: np.random.Generator, size: int) -> np.ndarray:
    """Photo-like concrete: cloudy grey with stains, pits and grain."""
    grey = colour_with_luminance(rng, float(rng.uniform(0.38, 0.6)), rng.uniform(0.0, 0.1))
    stains = _fractal_noise(rng, size, 5)
    img = grey * (0.86 + 0.18 * stains)[..., None]
    pits = cv2.dilate((rng.uniform(0.0, 1.0, (size, size)) < 0.002).astype(np.uint8), np.ones((2, 2), np.uint8)) > 0
    img[pits] *= 0.78
    return img + _grain(rng, size, 4.0)


def blueprint(rng: np.random.Generator, size: int) -> np.ndarray:
    """A blueprint: dark blue with a faint lighter grid and mottling."""
    base = tinted(float(rng.uniform(0.01, 0.025)), np.array([0.02, rng.uniform(0.1, 0.2), 1.0]))
    line = tinted(0.045, np.array([0.1, 0.3, 1.0]))
    spacing, offset = int(rng.integers(18, 33)), int(rng.integers(0, 18))
    img = _blend(base * 0.9, base * 1.1, _fractal_noise(rng, size, 3))
    img[_line_grid(size, spacing, offset)] = line
    return img + _grain(rng, size, 1.0)


def bokeh(rng: np.random.Generator, size: int) -> np.ndarray:
    """Photo-like out-of-focus background: soft discs of light of one tone over a blurred base."""
    tone = _tone(rng, 0.6)
    img = _blend(tone_colour(rng, tone, 0.5), tone_colour(rng, tone, 0.5), _smooth_noise(rng, size, 3))
    for _ in range(int(rng.integers(6, 14))):
        cx, cy = rng.uniform(0, size, 2)
        r = rng.uniform(0.05, 0.18) * size
        # Only the disc's bounding box is touched: outside it the disc weight is zero.
        x0, x1 = max(int(cx - r), 0), min(int(cx + r) + 2, size)
        y0, y1 = max(int(cy - r), 0), min(int(cy + r) + 2, size)
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        disc = np.clip((r - np.hypot(xx - cx, yy - cy)) / (0.25 * r), 0.0, 1.0)
        patch = img[y0:y1, x0:x1]
        img[y0:y1, x0:x1] = patch + (tone_colour(rng, tone, 0.7).astype(np.float32) - patch) * (0.5 * disc)[..., None]
    return img + _grain(rng, size, 2.0)


BackgroundFn = Callable[[np.random.Generator, int], np.ndarray]

PLAIN: dict[str, BackgroundFn] = {"solid": solid}
# Textured backgrounds of the training hard style (the converter's hard and mixed).
HARD: dict[str, BackgroundFn] = {
    "paper": paper,
    "whiteboard": whiteboard,
    "chalkboard": chalkboard,
    "gradient": gradient,
    "noise": noise,
    "wood": wood,
    "canvas": canvas,
}
# Held out: only the suite's hard level draws these, never a conversion.
HELD_OUT: dict[str, BackgroundFn] = {
    "kraft": kraft,
    "graph_paper": graph_paper,
    "cork": cork,
    "denim": denim,
    "concrete": concrete,
    "blueprint": blueprint,
    "bokeh": bokeh,
}
_ALL: dict[str, BackgroundFn] = {**PLAIN, **HARD, **HELD_OUT}


def background(kind: str, rng: np.random.Generator, size: int) -> np.ndarray:
    """A (size, size, 3) uint8 RGB background of the given kind."""
    out = np.clip(np.rint(_ALL[kind](rng, size)), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(np.broadcast_to(out, (size, size, 3)))
