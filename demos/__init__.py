"""Demonstrations: mixed-quality collection in each simulator's native HDF5 format
(``demos.collect``), reading and assembling native files (``demos.native``), the conversion
script (``demos.convert``: training dataset, cross-simulator, merge), ``demos.summary`` and
``demos.verify``. See docs/demonstrations.md."""
