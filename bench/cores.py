"""The cores this process may run on, and the worker count the commands default to (light: the
command line reads it when it builds its help)."""

from __future__ import annotations

import os


def usable_cores() -> int:
    """The logical CPUs this process may run on (its affinity mask; a container's or ``taskset``'s
    limit), not the host's count."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def default_jobs() -> int:
    """``mocapbench run``'s default worker count: one process per usable core. Processes, not
    threads, fill the cores: a render's tracer gains only 1.3x from a second thread (measured with
    `mocapbench perf --estimate`'s probes), and the detectors and methods run one thread each."""
    return usable_cores()


def pool_context():
    """A process pool's start method: fork (the workers start at once, with this process's imports)
    unless this process has loaded drjit: a forked child keeps only the forking thread, and drjit's
    thread pool (alive after a render here, as in a test session) would wait on threads that are not
    there; spawn then. (numpy's OpenBLAS threads are fork-safe: OpenBLAS rebuilds its pool in the child.)"""
    import multiprocessing
    import sys

    return multiprocessing.get_context("spawn" if "drjit" in sys.modules else "fork")
