"""Package layout for setuptools; every other piece of metadata is in pyproject.toml.

``gepwb.datasets`` is the top-level ``datasets/`` folder (the bundled rig datasets, and the
bench-like records in ``datasets/bench``, a measured engine map in ``datasets/maps``), mapped
into the package at build time so that git keeps one copy of the CSVs.
"""

from setuptools import find_packages, setup

setup(
    packages=[*find_packages(include=["gepwb*", "baselines*", "rig*"]), "gepwb.datasets",
              "gepwb.datasets.bench", "gepwb.datasets.maps"],
    package_dir={"gepwb.datasets": "datasets"},
)
