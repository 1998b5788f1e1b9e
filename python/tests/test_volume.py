"""open(): levels and slices against the command line's export, dask, metadata."""
import numpy as np
import pytest

import sparsecast
from conftest import cli, volume_of


def exported(tmp_path, scv, level, shape, dtype):
    out = tmp_path / f"level{level}.raw"
    cli("export", scv, "-o", out, "--level", level)
    return np.fromfile(out, dtype=dtype).reshape(shape)


def test_metadata(data):
    v = sparsecast.open(data["scv"])
    assert v.shape == (32, 40, 48) and v.ndim == 3 and v.dtype == np.uint8
    assert v.spacing == (2.0, 1.0, 1.0)  # convert --spacing 1,1,2 is x, y, z; numpy's order is z, y, x
    assert v.format == "scv" and len(v.levels) >= 2
    assert [l.shape for l in v.levels[:2]] == [(32, 40, 48), (16, 20, 24)]
    (ch,) = v.channels
    assert ch["index"] == 0 and ch["color"] == (1.0, 1.0, 1.0) and ch["window"][1] >= ch["window"][0]


SLICES = [
    (Ellipsis,),
    (slice(3, 29), slice(5, 33), slice(7, 41)),
    (5,),
    (slice(None, None, 3), slice(1, None, 2), slice(None, None, -1)),
    (-1, slice(2, 9), 17),
    (Ellipsis, 0),
    (slice(10, 10),),
    (slice(-5, None), Ellipsis, slice(40, 100)),
]


@pytest.mark.parametrize("key", SLICES)
def test_level_slices_equal_export(data, tmp_path, key):
    v = sparsecast.open(data["scv"])
    for level in range(len(v.levels)):
        lv = v.levels[level]
        whole = exported(tmp_path, data["scv"], level, lv.shape, np.uint8)
        k = tuple(min(max(i, -lv.shape[a]), lv.shape[a] - 1) if isinstance(i, int) else i for a, i in enumerate(key))
        got = lv[k]
        assert isinstance(got, np.ndarray)
        assert np.array_equal(got, whole[k]), (level, key)
    assert np.array_equal(np.asarray(v.levels[0]), volume_of(data["raw"], (32, 40, 48), np.uint8))


def test_channels_level_equals_export(data, tmp_path):
    v = sparsecast.open(data["two"])
    assert v.shape == (2, 32, 40, 48) and len(v.channels) == 2
    assert [c["name"] for c in v.channels] == ["blobs_48x40x32_uint8", "blobs2_48x40x32_uint8"]
    assert v.channels[0]["color"] != v.channels[1]["color"]  # the palette: magenta and green
    for level in (0, 1):
        lv = v.levels[level]
        whole = exported(tmp_path, data["two"], level, lv.shape, np.uint8)  # channel after channel: (c, z, y, x)
        assert np.array_equal(lv[...], whole)
        assert np.array_equal(lv[1, 3:9, :, 2], whole[1, 3:9, :, 2])
    assert np.array_equal(v[0], volume_of(data["raw"], (32, 40, 48), np.uint8))
    assert np.array_equal(v[1], volume_of(data["other"], (32, 40, 48), np.uint8))


def test_raw_open(data):
    v = sparsecast.open(data["raw16"])
    assert v.shape == (30, 36, 40) and v.dtype == np.uint16 and len(v.levels) == 1
    assert np.array_equal(v[2:5, ::2, 7], volume_of(data["raw16"], (30, 36, 40), np.uint16)[2:5, ::2, 7])
    w = sparsecast.open(data["raw16"], dims=(36, 30, 40), dtype="uint16", spacing=(3, 2, 1))
    assert w.shape == (36, 30, 40) and w.spacing == (3.0, 2.0, 1.0)


def test_dask_sum_equals_numpy(data):
    da = pytest.importorskip("dask.array")
    v = sparsecast.open(data["two"])
    for lv in v.levels:
        d = da.from_array(lv)
        assert d.shape == lv.shape and d.dtype == lv.dtype
        assert int(d.sum().compute()) == int(np.asarray(lv).sum(dtype=np.uint64))
        assert np.array_equal(d[:, 1:4].compute(), lv[:, 1:4])


def test_index_errors(data):
    lv = sparsecast.open(data["scv"]).levels[0]
    with pytest.raises(IndexError):
        lv[32]
    with pytest.raises(IndexError):
        lv[0, 0, 0, 0]
    with pytest.raises(TypeError):
        lv[[1, 2]]
