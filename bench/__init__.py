"""mocapbench: a physically-rendered synthetic benchmark for video motion capture."""

__version__ = "0.1.0"
