"""The napari reader: the npe2 manifest's contents and get_reader's layer data (napari itself is
not in Debian, so nothing here imports it)."""
import importlib.metadata
import os

import numpy as np
import pytest

import sparsecast
from sparsecast import _napari


def test_manifest():
    yaml = pytest.importorskip("yaml", reason="python3-yaml is needed to read napari.yaml")
    path = os.path.join(os.path.dirname(sparsecast.__file__), "napari.yaml")
    m = yaml.safe_load(open(path))
    assert m["name"] == "sparsecast"
    (command,) = m["contributions"]["commands"]
    (reader,) = m["contributions"]["readers"]
    assert reader["command"] == command["id"] and "*.scv" in reader["filename_patterns"]
    module, function = command["python_name"].split(":")
    assert module == "sparsecast._napari" and callable(getattr(_napari, function))
    # npe2 finds the manifest through the distribution's entry point.
    dist = importlib.metadata.distribution("sparsecast")
    (ep,) = [e for e in dist.entry_points if e.group == "napari.manifest"]
    assert ep.value == "sparsecast:napari.yaml"


def test_get_reader_refuses_other_files(data, tmp_path):
    assert _napari.get_reader(str(data["raw"])) is None
    assert _napari.get_reader(str(tmp_path / "missing.scv")) is None
    assert _napari.get_reader([str(data["scv"]), str(data["scv"])]) is None


def test_single_channel_layer(data):
    reader = _napari.get_reader(str(data["scv"]))
    (layer,) = reader(str(data["scv"]))
    levels, kwargs, kind = layer
    assert kind == "image" and kwargs["multiscale"] and kwargs["blending"] == "additive"
    v = sparsecast.open(data["scv"])
    assert [l.shape for l in levels] == [l.shape for l in v.levels]
    assert kwargs["scale"] == (2.0, 1.0, 1.0) and kwargs["translate"] == (0.0, 0.0, 0.0)
    assert kwargs["colormap"] == "gray"
    lo, hi = kwargs["contrast_limits"]
    assert lo < hi and (lo, hi) == tuple(v.channels[0]["window"])
    assert np.array_equal(levels[1][3], v.levels[1][3])


def test_channel_layers(data):
    layers = _napari.get_reader(str(data["two"]))(str(data["two"]))
    assert len(layers) == 2
    v = sparsecast.open(data["two"])
    for c, (levels, kwargs, kind) in enumerate(layers):
        assert kwargs["name"] == v.channels[c]["name"] and kwargs["blending"] == "additive"
        assert levels[0].shape == (32, 40, 48) and levels[0].ndim == 3 and levels[0].dtype == np.uint8
        assert np.array_equal(np.asarray(levels[1]), v.levels[1][c])
        assert np.array_equal(levels[0][5, 2:7], v.levels[0][c, 5, 2:7])
    assert layers[0][1]["colormap"] == "magenta" and layers[1][1]["colormap"] == "green"


def test_ome_zarr_layers(data, tmp_path):
    store = tmp_path / "v.ome.zarr"
    sparsecast.export(data["scv"], store)
    reader = _napari.get_reader(str(store))
    assert reader is not None
    ((levels, kwargs, _),) = reader(str(store))
    v = sparsecast.open(data["scv"])
    assert len(levels) == len(v.levels) and kwargs["scale"] == (2.0, 1.0, 1.0)
    for a, b in zip(levels, v.levels):
        assert np.array_equal(np.asarray(a), np.asarray(b))
