"""Floor 3: the ``gepwb`` command line."""
