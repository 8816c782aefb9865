"""The synthetic ground mat the downward camera sees (the report's "mat of synthetic
features", Sec. VII): random rectangles, blobs and checker patches at several scales
over a smooth background, so that corners exist from 0.3 m to tens of metres of altitude.

The texture tiles seamlessly (shapes near an edge are drawn wrapped), so the ground is
infinite when sampled with ``cv2.BORDER_WRAP``. ``texture_pyramid`` caches the image
and its 2x-down levels per (seed, size, density, margin): building it costs ~1 s once.
With ``margin_px > 0`` each level also carries, right of and below the tile, margin_px
texels of its own wrap-around: a window that starts inside the tile and is at most
margin_px wider than the tile then reads real texels only, and OpenCV's remap keeps to
its vectorised in-bounds path (its per-pixel BORDER_WRAP path costs ~5x more).
With ``cache_dir`` the mat itself (``make_texture``, the ~1 s part) is also kept as a .npy
file, keyed by its parameters, this module's source and the cv2/numpy versions, so that
every flight process of an experiment loads it instead of drawing it again (the same
texels: a file is only ever written from ``make_texture``). The padded pyramid itself is
kept there too and memory-mapped read-only (``np.load(mmap_mode="r")``): a camera starts
without building it (~60 MB of pyrDown and pad), its resident pages are the texels the
frames actually sampled, and the processes of an experiment share them in the page cache.
"""
from __future__ import annotations

import functools
import hashlib
import logging
import os
from pathlib import Path

import cv2
import numpy as np

log = logging.getLogger(__name__)


def _smooth_background(rng: np.random.Generator, size_px: int) -> np.ndarray:
    """Low-frequency gray variation (periodic, so the tile wraps): float32 around 128."""
    coarse = rng.normal(0.0, 25.0, (16, 16)).astype(np.float32)
    tiled = np.tile(coarse, (3, 3))
    big = cv2.resize(tiled, (3 * size_px, 3 * size_px), interpolation=cv2.INTER_CUBIC)
    return 128.0 + big[size_px:2 * size_px, size_px:2 * size_px]


def _wrapped_offsets(cx: float, cy: float, r: float, size_px: int) -> list[tuple[float, float]]:
    """The positions at which a shape of radius r must be drawn so the tile wraps."""
    xs = [0.0] + ([size_px] if cx - r < 0 else []) + ([-size_px] if cx + r >= size_px else [])
    ys = [0.0] + ([size_px] if cy - r < 0 else []) + ([-size_px] if cy + r >= size_px else [])
    return [(cx + dx, cy + dy) for dx in xs for dy in ys]


def _draw_rectangle(img: np.ndarray, rng: np.random.Generator, cx: float, cy: float, r: float) -> None:
    angle = rng.uniform(0.0, 180.0)
    aspect = rng.uniform(0.4, 1.0)
    gray = int(rng.integers(0, 256))
    for x, y in _wrapped_offsets(cx, cy, r, img.shape[0]):
        box = cv2.boxPoints(((x, y), (2 * r, 2 * r * aspect), angle))
        cv2.fillConvexPoly(img, np.round(box * 16).astype(np.int32), gray, cv2.LINE_AA, 4)


def _draw_blob(img: np.ndarray, rng: np.random.Generator, cx: float, cy: float, r: float) -> None:
    gray = int(rng.integers(0, 256))
    axes = (int(r * 16), int(r * rng.uniform(0.5, 1.0) * 16))
    angle = rng.uniform(0.0, 180.0)
    for x, y in _wrapped_offsets(cx, cy, r, img.shape[0]):
        cv2.ellipse(img, (int(x * 16), int(y * 16)), axes, angle, 0, 360, gray, -1, cv2.LINE_AA, 4)


def _draw_checker(img: np.ndarray, rng: np.random.Generator, cx: float, cy: float, r: float) -> None:
    n = int(rng.integers(2, 5))
    cell = 2 * r / n
    lo, hi = sorted(int(v) for v in rng.integers(0, 256, 2))
    hi = max(hi, lo + 80) if lo + 80 <= 255 else hi
    for x, y in _wrapped_offsets(cx, cy, r, img.shape[0]):
        for i in range(n):
            for j in range(n):
                x0, y0 = x - r + i * cell, y - r + j * cell
                pts = np.array([[x0, y0], [x0 + cell, y0], [x0 + cell, y0 + cell], [x0, y0 + cell]])
                gray = hi if (i + j) % 2 else lo
                cv2.fillConvexPoly(img, np.round(pts * 16).astype(np.int32), gray, cv2.LINE_AA, 4)


_SHAPES = (_draw_rectangle, _draw_rectangle, _draw_blob, _draw_checker)


def make_texture(seed: int, size_px: int, m_per_px: float, shapes_per_m2: float) -> np.ndarray:
    """The ground mat, (size_px, size_px) uint8. Shape radii are log-uniform in 0.6..15 cm."""
    rng = np.random.default_rng(seed)
    img = np.clip(_smooth_background(rng, size_px), 0, 255).astype(np.uint8)
    area_m2 = (size_px * m_per_px) ** 2
    n_shapes = int(shapes_per_m2 * area_m2)
    radii_px = np.exp(rng.uniform(np.log(0.006), np.log(0.15), n_shapes)) / m_per_px
    # draw large shapes first so small ones stay visible on top
    for r in np.sort(radii_px)[::-1]:
        cx, cy = rng.uniform(0, size_px, 2)
        _SHAPES[int(rng.integers(0, len(_SHAPES)))](img, rng, float(cx), float(cy), float(r))
    grain = rng.normal(0.0, 4.0, img.shape).astype(np.float32)
    return np.clip(img.astype(np.float32) + grain, 0, 255).astype(np.uint8)


def texture_key(seed: int, size_px: int, m_per_px: float, shapes_per_m2: float) -> str:
    """Hex digest of everything the mat's texels depend on."""
    blob = repr((seed, size_px, m_per_px, shapes_per_m2, cv2.__version__, np.__version__,
                 Path(__file__).read_bytes())).encode()
    return hashlib.sha256(blob).hexdigest()[:24]


def cached_texture(seed: int, size_px: int, m_per_px: float, shapes_per_m2: float, cache_dir: str) -> np.ndarray:
    """``make_texture``, loaded from / stored to ``cache_dir`` ("" = no file)."""
    if not cache_dir:
        return make_texture(seed, size_px, m_per_px, shapes_per_m2)
    path = Path(cache_dir).expanduser() / f"mat-{texture_key(seed, size_px, m_per_px, shapes_per_m2)}.npy"
    try:
        img = np.load(path)
        if img.shape == (size_px, size_px) and img.dtype == np.uint8:
            return img
    except (OSError, ValueError) as e:
        if path.exists():
            log.warning("ignoring unreadable texture cache %s: %s", path, e)
    img = make_texture(seed, size_px, m_per_px, shapes_per_m2)
    try:
        _save_atomic(path, img)
    except OSError as e:
        log.warning("texture cache %s not written: %s", path, e)
    return img


@functools.lru_cache(maxsize=4)
def texture_pyramid(seed: int, size_px: int, m_per_px: float, shapes_per_m2: float,
                    levels: int = 6, margin_px: int = 0, cache_dir: str = "") -> tuple[np.ndarray, ...]:
    """Level 0 is the texture; level L has texel size m_per_px * 2**L (cv2.pyrDown).

    Level L is (n_L + margin_px, n_L + margin_px) uint8, n_L = size_px >> L: the tile
    is ``level[:n_L, :n_L]`` and the rest repeats it (``np.pad`` mode "wrap"). With
    ``cache_dir`` the levels are read-only memory maps of files written from this build.
    """
    if not cache_dir:
        return _build_pyramid(seed, size_px, m_per_px, shapes_per_m2, levels, margin_px, cache_dir)
    key = texture_key(seed, size_px, m_per_px, shapes_per_m2)
    paths = [Path(cache_dir).expanduser() / f"pyramid-{key}-{levels}-{margin_px}-L{i}.npy"
             for i in range(len(_level_sizes(size_px, levels)))]
    mapped = _map_levels(paths, [n + margin_px for n in _level_sizes(size_px, levels)])
    if mapped is not None:
        return mapped
    pyr = _build_pyramid(seed, size_px, m_per_px, shapes_per_m2, levels, margin_px, cache_dir)
    try:
        for path, level in zip(paths, pyr, strict=True):
            _save_atomic(path, level)
    except OSError as e:
        log.warning("texture pyramid cache in %s not written: %s", cache_dir, e)
        return pyr
    return _map_levels(paths, [level.shape[0] for level in pyr]) or pyr


def _level_sizes(size_px: int, levels: int) -> list[int]:
    """The tile side of each level _build_pyramid makes (cv2.pyrDown: (n + 1) // 2)."""
    sizes = [size_px]
    while len(sizes) < levels and sizes[-1] >= 64:
        sizes.append((sizes[-1] + 1) // 2)
    return sizes


def _map_levels(paths: list[Path], sides: list[int]) -> tuple[np.ndarray, ...] | None:
    """The levels memory-mapped read-only, or None unless every file has its expected shape."""
    try:
        out = tuple(np.load(p, mmap_mode="r") for p in paths)
    except (OSError, ValueError):
        return None
    if any(a.shape != (n, n) or a.dtype != np.uint8 for a, n in zip(out, sides, strict=True)):
        return None
    return out


def _save_atomic(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    with tmp.open("wb") as f:
        np.save(f, array)
    tmp.replace(path)


def _build_pyramid(seed: int, size_px: int, m_per_px: float, shapes_per_m2: float,
                   levels: int, margin_px: int, cache_dir: str) -> tuple[np.ndarray, ...]:
    pyr = [cached_texture(seed, size_px, m_per_px, shapes_per_m2, cache_dir)]
    for _ in range(levels - 1):
        if pyr[-1].shape[0] < 64:
            break
        pyr.append(cv2.pyrDown(pyr[-1], borderType=cv2.BORDER_WRAP))
    if margin_px > 0:
        pyr = [np.pad(level, ((0, margin_px), (0, margin_px)), mode="wrap") for level in pyr]
    for level in pyr:
        level.setflags(write=False)
    return tuple(pyr)
