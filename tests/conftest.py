"""Shared pytest set-up: float32 JAX on the CPU, small shapes."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Tests that call `cidjax.cli.main` in-process must not turn on the persistent
# compilation cache for the rest of the worker (in the home folder); set
# CIDJAX_COMPILE_CACHE to a folder to share one across test runs on purpose.
os.environ.setdefault("CIDJAX_COMPILE_CACHE", "off")

from cidjax import compile_cache  # noqa: E402

compile_cache.enable()  # a no-op unless CIDJAX_COMPILE_CACHE names a folder
