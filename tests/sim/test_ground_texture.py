"""The texture pyramid from the disk cache (memory-mapped) has the texels of the one built
in memory, and a cache file of the wrong shape is rebuilt, not used."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from services.sim.ground_texture import texture_pyramid

ARGS = (3, 256, 0.01, 40.0)


def _fresh(**kw) -> tuple[np.ndarray, ...]:
    texture_pyramid.cache_clear()
    return texture_pyramid(*ARGS, levels=4, margin_px=64, **kw)


def test_mapped_pyramid_equals_the_built_one_and_is_read_only(tmp_path: Path):
    built = _fresh()
    first = _fresh(cache_dir=str(tmp_path))     # builds, writes, maps
    again = _fresh(cache_dir=str(tmp_path))     # maps only
    assert [len(p) for p in (built, first, again)] == [4, 4, 4]     # 256, 128, 64, 32
    for a, b, c in zip(built, first, again, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
        assert isinstance(c, np.memmap) and not c.flags.writeable


def test_a_cache_file_of_the_wrong_shape_is_rebuilt(tmp_path: Path):
    _fresh(cache_dir=str(tmp_path))
    level1 = next(tmp_path.glob("pyramid-*-L1.npy"))
    np.save(level1, np.zeros((5, 5), np.uint8))
    rebuilt = _fresh(cache_dir=str(tmp_path))
    np.testing.assert_array_equal(rebuilt[1], _fresh()[1])
    assert np.load(level1).shape == rebuilt[1].shape
