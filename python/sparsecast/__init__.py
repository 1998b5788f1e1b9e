"""sparsecast from Python: open volumes as lazy numpy-like pyramids, render them to numpy arrays,
convert and export brick files (docs/python.md).

Axes follow numpy: volumes are (z, y, x), or (c, z, y, x) with channels, in C order; ``shape``,
``spacing`` and ``origin`` are (z, y, x). Camera positions and clip boxes are world coordinates
(x, y, z) as on the command line and in scene files (voxels times spacing).
"""
import os as _os

from ._sparsecast import Error, Level, Renderer, Scene, Volume
from . import _sparsecast as _C

for _cls in (Error, Level, Renderer, Scene, Volume):
    _cls.__module__ = "sparsecast"  # tracebacks and reprs say sparsecast.Error, not sparsecast._sparsecast.Error

__all__ = ["Error", "Level", "Renderer", "Scene", "Volume", "convert", "export", "open", "render"]
__version__ = "0.1.0"


def open(path, **reader_options):
    """Opens a volume: a .scv brick file (every level and channel, read brick by brick as sliced)
    or any other format sparsecast reads (raw, NRRD, TIFF, NIfTI, OpenVDB, Zarr; read whole on
    first access). ``reader_options``: ``dims`` and ``dtype`` for raw files, ``spacing`` (z, y, x),
    ``channel``, ``timepoint``, ``level`` (an OME-Zarr dataset), ``allow_truncated``."""
    return _C._open(_os.fspath(path), reader_options)


def render(source=None, **options):
    """Renders ``source`` (a path, a Volume or a numpy array (z, y, x)) to a (h, w, 4) uint8 array.

    Options are the command line's, typed: ``size=(w, h)``, ``view='+z'`` or ``eye``/``at``/``up``
    (x, y, z) with ``fov``, ``ortho``, ``ortho_height``; ``tf`` ('ramp:LO:HI', a path,
    ``{'points': ...}`` or ``[(value, r, g, b, a), ...]``); ``range=(lo, hi)``; ``blend``;
    ``channels`` ([0, 2], or looks ``[{'index': 0, 'color': ..., 'window': ...}]``); ``sampling``,
    ``ess``, ``filter``, ``cells``, ``block``, ``ert``, ``ert_threshold``; ``shading``, ``jitter``,
    ``gradient_opacity``, ``effects`` (the scene file's object); ``clip``; ``overlays``
    (``('scale_bar', 'axes', 'colorbar')``, ``'scale-bar,axes'`` or ``'none'``) with ``scale_unit``; ``residency``,
    ``budget``, ``max_image_bytes``; ``device``; ``spacing`` (z, y, x); ``dims``, ``dtype`` (raw
    paths); ``scene=Scene`` supplies whatever these leave out. The GIL is released while it runs.
    """
    return _C.render(source, **options)


def convert(src, dst, *, progress=None, **options):
    """Converts a volume (a path, or a list of paths: one channel each) into the .scv brick file
    ``dst``. ``progress(done, total)`` is called with level-0 slices done (on the calling thread);
    Ctrl-C or an exception it raises stops the conversion, leaving no output. Options: ``force``,
    ``dims`` and ``dtype`` (raw), ``spacing`` (z, y, x), ``channel``, ``timepoint``, ``level``,
    ``pyramid`` ('mean' or 'max'), ``zstd_level``, ``allow_truncated``. Returns a dict of stats."""
    return _C.convert(src, _os.fspath(dst), progress=progress, **options)


def export(src, dst, *, progress=None, **options):
    """Writes one level of a .scv file as raw (``level=``), or every level as OME-Zarr (a ``.zarr``
    name or ``format='ome-zarr'``: ``zarr_version``, ``chunk`` and ``shard`` (z, y, x),
    ``compressor``, ``clevel``, ``levels``, ``name``). ``progress(bytes_done, total)``; Ctrl-C
    leaves no output, as for convert."""
    return _C.export(_os.fspath(src), _os.fspath(dst), progress=progress, **options)
