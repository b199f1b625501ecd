"""A persistent XLA compilation cache, so that a second run does not compile again.

Compiling cidjax's programs takes tens of seconds on a CPU (a CID closed loop about
45 s, a Tag search about 30 s). JAX can keep compiled programs on disk and load them
when the same program (same code, shapes, static settings, JAX and XLA versions) is
compiled again. Every `cidjax` command turns this on (`cidjax.cli.main`); library code
never changes JAX's global settings on import: call `enable()` yourself to use it.

Where: `$CIDJAX_COMPILE_CACHE` if set (a folder; `off`, `0`, `false`, `no` or an empty
value turn the cache off), else `$XDG_CACHE_HOME/cidjax/xla` (`~/.cache/cidjax/xla`);
on other systems than Linux only when `CIDJAX_COMPILE_CACHE` names a folder (loading
large cached CPU programs has crashed on macOS with older jaxlib). Entries go into a
subfolder per machine (`machine_tag`: jaxlib version, architecture, a digest of the CPU's
feature flags), so that a folder shared by several machines or jaxlib installs never
hands one a program compiled for another (XLA:CPU also refuses a program built for CPU
features the host lacks, and recompiles). A folder set with JAX's own
`JAX_COMPILATION_CACHE_DIR` is kept as it is.

The cache is capped at `DEFAULT_MAX_BYTES` (least recently used entries are evicted;
JAX then locks the folder with `filelock`, so concurrent runs share it safely). Only
programs that took at least a second to compile are stored (JAX's default). Cached programs give the
same numbers as freshly compiled ones; timings labelled "compile" then measure the load.
JAX treats the folder as trusted code: do not point it at a folder others can write.
"""

from __future__ import annotations

import hashlib
import os
import platform
from collections.abc import Mapping
from pathlib import Path

ENV_VAR = "CIDJAX_COMPILE_CACHE"
OFF_VALUES = ("", "0", "off", "false", "no")
DEFAULT_MAX_BYTES = 4 << 30


def cache_dir(environ: Mapping[str, str] | None = None, system: str | None = None) -> Path | None:
    """The cache root the environment asks for, or None when the cache is off (`system`:
    the OS name, `platform.system()` unless given)."""
    env = os.environ if environ is None else environ
    value = env.get(ENV_VAR)
    if value is not None:
        if value.strip().lower() in OFF_VALUES:
            return None
        return Path(value).expanduser()
    if (system or platform.system()) != "Linux":
        return None
    base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "cidjax" / "xla"


def machine_tag() -> str:
    """`jaxlib-<version>-<arch>-<8 hex digits of the CPU feature flags>`: one cache
    subfolder per kind of machine and jaxlib install."""
    import jaxlib.version

    flags = platform.processor()
    try:
        with open("/proc/cpuinfo") as handle:
            flags = next((line for line in handle if line.startswith("flags")), flags)
    except OSError:
        pass
    digest = hashlib.sha256(" ".join(sorted(flags.split())).encode()).hexdigest()[:8]
    return f"jaxlib-{jaxlib.version.__version__}-{platform.machine()}-{digest}"


def enable(
    path: str | os.PathLike | None = None, max_bytes: int = DEFAULT_MAX_BYTES
) -> Path | None:
    """Turn JAX's persistent compilation cache on; returns the folder used (or None).

    path: the cache root; None takes `cache_dir()`. Entries go to `root/machine_tag()`
    (created if missing). A folder already set in JAX's config (e.g. by
    `JAX_COMPILATION_CACHE_DIR`) wins over both and is used as it is. max_bytes:
    the size cap, applied unless JAX's `jax_compilation_cache_max_size` is already set.
    Call it before the first compilation that should be cached.
    """
    import jax

    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    root = Path(path).expanduser() if path is not None else cache_dir()
    if root is None:
        return None
    folder = root / machine_tag()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    if jax.config.jax_compilation_cache_max_size == -1:
        jax.config.update("jax_compilation_cache_max_size", int(max_bytes))
    return folder
