"""Procedural, seamlessly tiling textures (noise, asphalt, paving, brick, wood, foliage, roof tiles,
facades with windows), generated with numpy/OpenCV and written once as PNG files; nothing is downloaded.

Every texture is periodic (its left edge continues its right edge, top continues bottom), so that a
repeated tile shows no seam: noise is made in the Fourier domain (periodic by construction) and
drawn shapes wrap around the edges. Each texture also carries a world size in metres (how much
surface one tile covers), which the mesh builders use for their texture coordinates.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

#: Bump when a generator changes, so that cached PNGs are regenerated.
TEXTURE_VERSION = 3


@dataclass(frozen=True)
class TextureSpec:
    """A texture file and the surface (metres) one tile of it covers: (along u, along v)."""

    name: str
    path: Path
    tile_m: tuple[float, float]


def fourier_noise(rng: np.random.Generator, shape: tuple[int, int], beta: float = 2.0, cutoff: float = 1.0) -> np.ndarray:
    """Periodic 1/f^beta noise scaled to [0, 1]; ``cutoff`` (0..1] drops frequencies above that fraction."""
    h, w = shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    f = np.sqrt(fx**2 + fy**2)
    f[0, 0] = 1.0
    amp = f ** (-beta / 2.0)
    amp[f > 0.5 * cutoff] = 0.0
    amp[0, 0] = 0.0
    spec = amp * (rng.standard_normal(amp.shape) + 1j * rng.standard_normal(amp.shape))
    n = np.fft.irfft2(spec, s=shape)
    n -= n.min()
    return n / max(n.max(), 1e-12)


def anisotropic_noise(rng: np.random.Generator, shape: tuple[int, int], stretch: float, beta: float = 2.0) -> np.ndarray:
    """Periodic noise stretched along the rows (wood grain, bark): frequencies along x scaled by ``stretch``."""
    h, w = shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :] * stretch
    f = np.sqrt(fx**2 + fy**2)
    f[0, 0] = 1.0
    amp = f ** (-beta / 2.0)
    amp[0, 0] = 0.0
    spec = amp * (rng.standard_normal(amp.shape) + 1j * rng.standard_normal(amp.shape))
    n = np.fft.irfft2(spec, s=shape)
    n -= n.min()
    return n / max(n.max(), 1e-12)


def _to_rgb(grey: np.ndarray, tint: tuple[float, float, float]) -> np.ndarray:
    """Grey in [0, 1] times an RGB tint -> uint8 (H, W, 3) in RGB order."""
    rgb = np.clip(grey[..., None] * np.asarray(tint)[None, None, :], 0.0, 1.0)
    return (rgb * 255.0 + 0.5).astype(np.uint8)


def _blur_wrap(img: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur that treats the image as periodic (OpenCV's blur has no wrap-around border)."""
    pad = 4
    big = np.pad(img, ((pad, pad), (pad, pad)), mode="wrap")
    return cv2.GaussianBlur(big, (0, 0), sigma)[pad:-pad, pad:-pad]


def _wrap_draw(img: np.ndarray, draw: Callable[[np.ndarray, int, int], None]) -> None:
    """Call ``draw(img, dx, dy)`` for the 9 periodic copies, so that shapes wrap around the edges."""
    h, w = img.shape[:2]
    for dy in (-h, 0, h):
        for dx in (-w, 0, w):
            draw(img, dx, dy)


def _speckles(rng: np.random.Generator, img: np.ndarray, count: int, radius: tuple[int, int], value: tuple[float, float]) -> None:
    h, w = img.shape[:2]
    xs, ys = rng.integers(0, w, count), rng.integers(0, h, count)
    rs = rng.integers(radius[0], radius[1] + 1, count)
    vs = rng.uniform(value[0], value[1], count)
    for x, y, r, v in zip(xs, ys, rs, vs):
        _wrap_draw(img, lambda im, dx, dy, x=x, y=y, r=r, v=v: cv2.circle(im, (int(x + dx), int(y + dy)), int(r), float(v), -1))


def asphalt(rng: np.random.Generator, n: int = 512) -> np.ndarray:
    """Dark asphalt: smooth tone variation, fine grain and light/dark aggregate stones."""
    base = 0.30 + 0.10 * fourier_noise(rng, (n, n), beta=2.5) + 0.10 * fourier_noise(rng, (n, n), beta=0.6)
    img = base.astype(np.float32)
    _speckles(rng, img, count=n * n // 160, radius=(1, 2), value=(0.50, 0.75))
    _speckles(rng, img, count=n * n // 220, radius=(1, 2), value=(0.10, 0.18))
    img = _blur_wrap(img, 0.6)
    return _to_rgb(img, (0.95, 0.95, 1.0))


def paving(rng: np.random.Generator, n: int = 512, slabs: int = 4) -> np.ndarray:
    """Concrete paving slabs (``slabs`` x ``slabs`` per tile) with dark joints and per-slab tone."""
    img = 0.55 + 0.12 * fourier_noise(rng, (n, n), beta=1.2)
    step = n // slabs
    for i in range(slabs):
        for j in range(slabs):
            img[i * step : (i + 1) * step, j * step : (j + 1) * step] += rng.uniform(-0.10, 0.10)
    img = img.astype(np.float32)
    _speckles(rng, img, count=n * n // 500, radius=(1, 2), value=(0.30, 0.45))
    for k in range(slabs):
        img[k * step : k * step + 3, :] = 0.22
        img[:, k * step : k * step + 3] = 0.22
    return _to_rgb(_blur_wrap(img, 0.7), (1.0, 0.98, 0.94))


def curb(rng: np.random.Generator, n: int = 256) -> np.ndarray:
    """Granite curb stones, one joint per tile."""
    img = (0.62 + 0.15 * fourier_noise(rng, (n, n), beta=0.8)).astype(np.float32)
    _speckles(rng, img, count=n * n // 120, radius=(1, 1), value=(0.3, 0.9))
    img[:, :4] = 0.25
    return _to_rgb(_blur_wrap(img, 0.6), (1.0, 1.0, 1.0))


def grass(rng: np.random.Generator, n: int = 512) -> np.ndarray:
    """Lawn: blotchy low-frequency tone with grass-blade grain and some dark clumps."""
    img = 0.35 + 0.25 * fourier_noise(rng, (n, n), beta=2.2) + 0.25 * fourier_noise(rng, (n, n), beta=0.3)
    img = img.astype(np.float32)
    _speckles(rng, img, count=n * n // 250, radius=(1, 3), value=(0.15, 0.3))
    _speckles(rng, img, count=n * n // 400, radius=(1, 2), value=(0.75, 0.95))
    return _to_rgb(img, (0.55, 0.85, 0.35))


def foliage(rng: np.random.Generator, n: int = 512, leaf: int = 6, tint=(0.45, 0.75, 0.30)) -> np.ndarray:
    """Leaves: many overlapping bright blobs on a dark interior, high local contrast (hedges, crowns)."""
    img = (0.12 + 0.15 * fourier_noise(rng, (n, n), beta=2.0)).astype(np.float32)
    h, w = n, n
    count = int(n * n / (leaf * leaf) * 0.9)
    xs, ys = rng.integers(0, w, count), rng.integers(0, h, count)
    ax = rng.integers(max(2, leaf // 2), leaf + 1, count)
    ay = rng.integers(max(1, leaf // 3), max(2, leaf // 2) + 1, count)
    ang = rng.uniform(0, 180, count)
    val = rng.uniform(0.35, 1.0, count)
    for x, y, a, b, t, v in zip(xs, ys, ax, ay, ang, val):
        _wrap_draw(
            img,
            lambda im, dx, dy, x=x, y=y, a=a, b=b, t=t, v=v: cv2.ellipse(
                im, (int(x + dx), int(y + dy)), (int(a), int(b)), float(t), 0, 360, float(v), -1
            ),
        )
    return _to_rgb(_blur_wrap(img, 0.5), tint)


def bark(rng: np.random.Generator, n: int = 256) -> np.ndarray:
    """Vertical bark furrows."""
    img = 0.25 + 0.45 * anisotropic_noise(rng, (n, n), stretch=0.08, beta=1.6)
    return _to_rgb(img.astype(np.float32), (0.75, 0.6, 0.45))


def wood(rng: np.random.Generator, n: int = 512, planks: int = 8, gap: float = 0.12, tint=(0.85, 0.65, 0.45)) -> np.ndarray:
    """Vertical planks with grain and dark gaps between them (fences, wooden siding turned sideways)."""
    grain = np.ascontiguousarray(anisotropic_noise(rng, (n, n), stretch=0.05, beta=1.5).T)
    img = 0.45 + 0.35 * grain
    step = n // planks
    for k in range(planks):
        img[:, k * step : (k + 1) * step] *= rng.uniform(0.8, 1.15)
        img[:, k * step : k * step + max(2, int(gap * step))] = 0.08
    img = img.astype(np.float32)
    for _ in range(planks * 2):  # knots
        x, y = int(rng.integers(0, n)), int(rng.integers(0, n))
        _wrap_draw(img, lambda im, dx, dy, x=x, y=y: cv2.ellipse(im, (x + dx, y + dy), (3, 6), 0, 0, 360, 0.2, -1))
    return _to_rgb(img, tint)


def bricks(rng: np.random.Generator, n: int = 512, rows: int = 16, cols: int = 4, tint=(0.80, 0.42, 0.32)) -> np.ndarray:
    """Running-bond brick wall: per-brick tone, light mortar joints, surface noise."""
    img = np.zeros((n, n), np.float32)
    bh, bw = n // rows, n // cols
    for r in range(rows):
        off = (bw // 2) * (r % 2)
        for c in range(cols + 1):
            x0 = c * bw - off
            tone = float(rng.uniform(0.45, 0.85))
            x_lo, x_hi = max(x0, 0), min(x0 + bw, n)
            if x_hi > x_lo:
                img[r * bh : (r + 1) * bh, x_lo:x_hi] = tone
            if x0 < 0:  # the part that wraps around to the right edge
                img[r * bh : (r + 1) * bh, n + x0 : n] = tone
    img += 0.12 * fourier_noise(rng, (n, n), beta=0.8).astype(np.float32) - 0.06
    mortar = 0.9
    for r in range(rows):
        img[r * bh : r * bh + 3, :] = mortar
        off = (bw // 2) * (r % 2)
        for c in range(cols + 1):
            x = (c * bw - off) % n
            img[r * bh : (r + 1) * bh, x : x + 3] = mortar
    return _to_rgb(_blur_wrap(img, 0.6), tint)


def plaster(rng: np.random.Generator, n: int = 512, tint=(0.95, 0.90, 0.80)) -> np.ndarray:
    """Rendered wall: soft blotches and fine roughness."""
    img = 0.65 + 0.15 * fourier_noise(rng, (n, n), beta=2.0) + 0.12 * fourier_noise(rng, (n, n), beta=0.4)
    img = img.astype(np.float32)
    _speckles(rng, img, count=n * n // 900, radius=(1, 2), value=(0.45, 0.6))
    return _to_rgb(img, tint)


def siding(rng: np.random.Generator, n: int = 512, boards: int = 16, tint=(0.75, 0.80, 0.85)) -> np.ndarray:
    """Horizontal wooden siding boards (shadow line under each board)."""
    grain = anisotropic_noise(rng, (n, n), stretch=0.05, beta=1.5)
    img = 0.55 + 0.25 * grain
    step = n // boards
    for k in range(boards):
        img[k * step : (k + 1) * step, :] *= rng.uniform(0.9, 1.08)
        img[k * step + step - 4 : k * step + step, :] = 0.2
    return _to_rgb(img.astype(np.float32), tint)


def roof_tiles(rng: np.random.Generator, n: int = 512, rows: int = 10, cols: int = 10, tint=(0.70, 0.32, 0.25)) -> np.ndarray:
    """Staggered clay roof tiles, each with a shading gradient (its curvature) and a dark lower lip."""
    img = np.zeros((n, n), np.float32)
    th, tw = n // rows, n // cols
    ramp = np.linspace(0.55, 1.0, th, dtype=np.float32)[:, None]
    across = (0.8 + 0.2 * np.sin(np.linspace(0, np.pi, tw, dtype=np.float32)))[None, :]
    for r in range(rows):
        off = (tw // 2) * (r % 2)
        for c in range(cols + 1):
            tone = float(rng.uniform(0.6, 1.0))
            block = tone * ramp * across
            x0 = c * tw - off
            for xs in (x0, x0 - n, x0 + n):
                lo, hi = max(xs, 0), min(xs + tw, n)
                if hi > lo:
                    img[r * th : (r + 1) * th, lo:hi] = block[:, lo - xs : hi - xs]
        img[(r + 1) * th - 3 : (r + 1) * th, :] = 0.12
    img += 0.08 * fourier_noise(rng, (n, n), beta=0.8).astype(np.float32)
    return _to_rgb(img, tint)


def _window(img: np.ndarray, rng: np.random.Generator, x0: int, y0: int, w: int, h: int, frame: float, panes: tuple[int, int]) -> None:
    """A window into ``img`` (grey float): frame, dark glass with a sky reflection gradient, mullions, sill."""
    fw = max(3, w // 14)
    img[y0 : y0 + h, x0 : x0 + w] = frame
    gy = np.linspace(0.35, 0.12, h - 2 * fw, dtype=np.float32)[:, None]
    glass = gy + 0.06 * rng.random((h - 2 * fw, w - 2 * fw), dtype=np.float32)
    if rng.random() < 0.5:  # curtains behind some panes
        glass[:, : (w - 2 * fw) // 3] += 0.35
    img[y0 + fw : y0 + h - fw, x0 + fw : x0 + w - fw] = glass
    nx, ny = panes
    for k in range(1, nx):
        x = x0 + k * w // nx
        img[y0 : y0 + h, x - fw // 2 : x + fw // 2 + 1] = frame
    for k in range(1, ny):
        y = y0 + k * h // ny
        img[y - fw // 2 : y + fw // 2 + 1, x0 : x0 + w] = frame
    img[y0 + h : y0 + h + fw + 2, x0 - fw : x0 + w + fw] = min(1.0, frame * 0.9)  # sill
    img[y0 + h + fw + 2 : y0 + h + fw + 5, x0 - fw : x0 + w + fw] *= 0.5  # its shadow


def facade(rng: np.random.Generator, wall: np.ndarray, n: int = 512, frame: float = 0.95) -> np.ndarray:
    """One facade bay (one window per storey) over a wall texture: the tile spans one bay and one storey."""
    grey = wall.astype(np.float32).mean(axis=2) / 255.0
    tint = wall.reshape(-1, 3).mean(axis=0) / 255.0
    tint = tint / max(tint.max(), 1e-6)
    img = grey.copy()
    w, h = int(n * 0.42), int(n * 0.48)
    _window(img, rng, (n - w) // 2, int(n * 0.26), w, h, frame, panes=(2, 2))
    out = _to_rgb(np.clip(img, 0, 1), (1.0, 1.0, 1.0)).astype(np.float32)
    # keep the wall's colour on the wall and render the window neutral
    mask = (np.abs(img - grey) > 1e-6)[..., None]
    coloured = np.clip(grey[..., None] * tint[None, None, :], 0, 1) * 255.0
    return np.where(mask, out, coloured).astype(np.uint8)


def door(rng: np.random.Generator, n: int = 256) -> np.ndarray:
    """A panelled wooden front door with its frame (tile = the whole door)."""
    img = (0.35 + 0.2 * np.ascontiguousarray(anisotropic_noise(rng, (n, n), stretch=0.05).T)).astype(np.float32)
    img[:, :10] = img[:, -10:] = 0.9
    img[:10, :] = 0.9
    for (y0, y1) in ((30, 110), (140, 240)):
        for (x0, x1) in ((30, 118), (138, 226)):
            img[y0:y1, x0:x1] *= 0.75
            img[y0 : y0 + 4, x0:x1] = 0.15
            img[y0:y1, x0 : x0 + 4] = 0.15
    cv2.circle(img, (200, 130), 7, 0.95, -1)
    return _to_rgb(img, (0.75, 0.55, 0.40))


def garage_door(rng: np.random.Generator, n: int = 256) -> np.ndarray:
    """Sectional garage door: horizontal panels."""
    img = (0.7 + 0.1 * fourier_noise(rng, (n, n), beta=1.0)).astype(np.float32)
    for k in range(0, n, n // 8):
        img[k : k + 4, :] = 0.3
    img[:, :8] = img[:, -8:] = 0.4
    return _to_rgb(img, (0.92, 0.92, 0.95))


#: name -> (generator(rng) -> RGB uint8, tile size in metres (u, v))
GENERATORS: dict[str, tuple[Callable[[np.random.Generator], np.ndarray], tuple[float, float]]] = {
    "asphalt": (asphalt, (4.0, 4.0)),
    "paving": (paving, (2.0, 2.0)),
    "curb": (curb, (1.0, 0.3)),
    "grass": (grass, (3.0, 3.0)),
    "hedge": (lambda r: foliage(r, leaf=5, tint=(0.35, 0.65, 0.25)), (1.5, 1.5)),
    "crown": (lambda r: foliage(r, leaf=8, tint=(0.50, 0.78, 0.32)), (2.5, 2.5)),
    "bark": (bark, (1.0, 2.0)),
    "fence": (wood, (2.0, 1.0)),
    "roof_red": (roof_tiles, (3.0, 3.0)),
    "roof_grey": (lambda r: roof_tiles(r, tint=(0.42, 0.42, 0.45)), (3.0, 3.0)),
    "door": (door, (1.1, 2.1)),
    "garage": (garage_door, (2.6, 2.1)),
}

#: facades: wall generator per style; each becomes a bay texture 2.6 m wide x 2.9 m (one storey)
FACADE_WALLS: dict[str, Callable[[np.random.Generator], np.ndarray]] = {
    "facade_brick_red": lambda r: bricks(r),
    "facade_brick_yellow": lambda r: bricks(r, tint=(0.92, 0.80, 0.55)),
    "facade_plaster_white": lambda r: plaster(r),
    "facade_plaster_ochre": lambda r: plaster(r, tint=(0.95, 0.78, 0.55)),
    "facade_siding_blue": lambda r: siding(r),
    "facade_siding_green": lambda r: siding(r, tint=(0.70, 0.82, 0.70)),
}
FACADE_TILE_M = (2.6, 2.9)


def ensure_textures(cache_dir: Path, seed: int = 0) -> dict[str, TextureSpec]:
    """Generate every texture into ``cache_dir`` once (kept if already there); return name -> spec."""
    cache_dir = Path(cache_dir)
    cache_dir.mkdir(parents=True, exist_ok=True)
    out: dict[str, TextureSpec] = {}
    entries: list[tuple[str, Callable[[np.random.Generator], np.ndarray], tuple[float, float]]] = [
        (name, gen, tile) for name, (gen, tile) in GENERATORS.items()
    ]
    for name, wall in FACADE_WALLS.items():
        entries.append((name, lambda r, wall=wall: facade(r, wall(r)), FACADE_TILE_M))
    for k, (name, gen, tile) in enumerate(entries):
        path = cache_dir / f"{name}_s{seed}_v{TEXTURE_VERSION}.png"
        if not path.is_file():
            rgb = gen(np.random.default_rng([seed, k, TEXTURE_VERSION]))
            tmp = path.with_suffix(".tmp.png")
            cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
            tmp.replace(path)
        out[name] = TextureSpec(name, path, tile)
    return out
