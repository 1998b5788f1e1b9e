"""napari reader (npe2 manifest napari.yaml): a .scv brick file or an OME-Zarr store as one image
layer per channel, its pyramid as multiscale data, ``scale`` from the spacing and ``translate``
from the origin (z, y, x), each channel's colour as its colormap, its window as contrast limits,
channels blended additively (napari's own channel_axis convention)."""
import os

import sparsecast

# napari's single-colour colormaps by name; other colours go as a black-to-colour list.
_NAMED = {(1.0, 1.0, 1.0): "gray", (1.0, 0.0, 0.0): "red", (0.0, 1.0, 0.0): "green", (0.0, 0.0, 1.0): "blue",
          (0.0, 1.0, 1.0): "cyan", (1.0, 0.0, 1.0): "magenta", (1.0, 1.0, 0.0): "yellow"}


class ChannelLevel:
    """One channel of a (c, z, y, x) Level as a lazy (z, y, x) array-like."""

    def __init__(self, level, channel):
        self._level, self._channel = level, channel
        self.shape = tuple(level.shape[1:])
        self.dtype = level.dtype
        self.ndim = 3

    def __getitem__(self, key):
        key = key if isinstance(key, tuple) else (key,)
        return self._level[(self._channel,) + key]

    def __array__(self, dtype=None):
        a = self[...]
        return a if dtype is None else a.astype(dtype, copy=False)


def _is_zarr(path):
    return os.path.isdir(path) and any(os.path.exists(os.path.join(path, f)) for f in (".zattrs", "zarr.json"))


def _levels(path):
    """The pyramid's levels, finest first, and the volume they belong to."""
    if path.endswith(".scv") or not os.path.isdir(path):
        v = sparsecast.open(path)
        return v, v.levels
    # An OME-Zarr multiscale: each dataset opened as its own volume (read on first access).
    first = sparsecast.open(path, level=0)
    levels = [first.levels[0]]
    for level in range(1, 16):
        try:
            levels.append(sparsecast.open(path, level=level).levels[0])
        except sparsecast.Error:
            break
    return first, levels


def _colormap(color):
    key = tuple(round(float(c), 6) for c in color)
    return _NAMED.get(key, [[0.0, 0.0, 0.0, 1.0], [key[0], key[1], key[2], 1.0]])


def read(path):
    """Layer data for napari: [(data, add_kwargs, "image"), ...], one per channel."""
    path = os.fspath(path)
    volume, levels = _levels(path)
    name = os.path.basename(path.rstrip("/"))
    layers = []
    for ch in volume.channels:
        if len(volume.channels) > 1:
            data = [ChannelLevel(level, ch["index"]) for level in levels]
        else:
            data = list(levels)
        lo, hi = ch["window"]
        if not hi > lo:
            hi = lo + 1  # a constant channel: napari needs lo < hi
        kwargs = {
            "name": ch["name"] if len(volume.channels) > 1 else name,
            "multiscale": len(data) > 1,
            "scale": tuple(volume.spacing),
            "translate": tuple(volume.origin),
            "colormap": _colormap(ch["color"]),
            "contrast_limits": (float(lo), float(hi)),
            "blending": "additive",
            "visible": bool(ch["visible"]),
            "metadata": {"sparsecast_path": path, "channel": ch["index"]},
        }
        layers.append((data if len(data) > 1 else data[0], kwargs, "image"))
    return layers


def get_reader(path):
    """npe2 reader contribution: `read` for a .scv file or an OME-Zarr store, else None."""
    if isinstance(path, (list, tuple)):
        if len(path) != 1:
            return None
        path = path[0]
    path = os.fspath(path)
    if path.endswith(".scv") and os.path.isfile(path):
        return read
    if _is_zarr(path):
        return read
    return None
