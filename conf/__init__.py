"""The Hydra configs of ``layoutmvs train`` (``train.yaml`` and its config groups).

This folder is the repository's top-level ``conf/``; the wheel installs it as the package
``layoutmvs.conf`` (``package-dir`` in pyproject.toml), which Hydra reads as ``pkg://layoutmvs.conf``.
In a source checkout without an install, :mod:`layoutmvs.train` registers it under that name.
The file exists because Hydra's ``pkg://`` source only accepts a package with an ``__init__.py``.
"""
