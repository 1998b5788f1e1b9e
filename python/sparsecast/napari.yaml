# npe2 manifest: napari opens .scv brick files (and OME-Zarr stores) through sparsecast's reader
# (sparsecast/_napari.py): every level as one multiscale layer per channel, scaled by the spacing.
name: sparsecast
display_name: sparsecast
contributions:
  commands:
    - id: sparsecast.get_reader
      python_name: sparsecast._napari:get_reader
      title: Open a volume with sparsecast
  readers:
    - command: sparsecast.get_reader
      accepts_directories: true
      filename_patterns: ["*.scv", "*.zarr", "*.ome.zarr"]
