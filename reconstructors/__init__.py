"""The shipped baseline methods.

Each is registered as an entry point of the mocapbench distribution (group
``mocapbench.reconstructors`` in pyproject.toml), exactly as a third-party
method is, and imported only when first used.
"""
