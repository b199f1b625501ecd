"""A persistent XLA compilation cache, so that a second run does not compile again.

Compiling cidjax's programs takes tens of seconds on a CPU (a CID closed loop about
45 s, a Tag search about 30 s). JAX can keep compiled programs on disk and load them
when the same program (same code, shapes, static settings, JAX and XLA versions) is
compiled again. Every `cidjax` command turns this on (`cidjax.cli.main`); library code
never changes JAX's global settings on import: call `enable()` yourself to use it.

Where: `$CIDJAX_COMPILE_CACHE` if set (a folder; `off`, `0`, `false`, `no` or an empty
value turn the cache off), else `$XDG_CACHE_HOME/cidjax/xla` (`~/.cache/cidjax/xla`).
A folder set with JAX's own `JAX_COMPILATION_CACHE_DIR` is kept as it is. The cache is
capped at `DEFAULT_MAX_BYTES` (least recently used entries are evicted; JAX then locks
the folder with `filelock`, so concurrent runs share it safely). Only programs that
took at least a second to compile are stored (JAX's default). Cached programs give the
same numbers as freshly compiled ones; timings labelled "compile" then measure the load.
JAX treats the folder as trusted code: do not point it at a folder others can write.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

ENV_VAR = "CIDJAX_COMPILE_CACHE"
OFF_VALUES = ("", "0", "off", "false", "no")
DEFAULT_MAX_BYTES = 4 << 30


def cache_dir(environ: Mapping[str, str] | None = None) -> Path | None:
    """The cache folder the environment asks for, or None when the cache is off."""
    env = os.environ if environ is None else environ
    value = env.get(ENV_VAR)
    if value is not None:
        if value.strip().lower() in OFF_VALUES:
            return None
        return Path(value).expanduser()
    base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "cidjax" / "xla"


def enable(path: str | os.PathLike | None = None, max_bytes: int = DEFAULT_MAX_BYTES):
    """Turn JAX's persistent compilation cache on; returns the folder used (or None).

    path: the folder (created if missing); None takes `cache_dir()`. A folder already
    set in JAX's config (e.g. by `JAX_COMPILATION_CACHE_DIR`) wins over both. max_bytes:
    the size cap, applied unless JAX's `jax_compilation_cache_max_size` is already set.
    Call it before the first compilation that should be cached.
    """
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    folder = Path(path).expanduser() if path is not None else cache_dir()
    if folder is None:
        return None
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    if jax.config.jax_compilation_cache_max_size == -1:
        jax.config.update("jax_compilation_cache_max_size", int(max_bytes))
    return folder
