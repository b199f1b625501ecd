"""Code of the user's own that a command should load: a Python file or an importable module.

`cidjax pomdp-bench --problem FILE.py:NAME` loads a user's `Problem` this way, and
`cidjax evaluate --plugin FILE.py` / `cidjax replay --plugin ...` import modules that
register planners of their own (`cidjax.planning.register_planner`).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from types import ModuleType

from cidjax.errors import UserError, UserFileNotFoundError


def import_user_module(target: str) -> ModuleType:
    """Import `target`: a path ending in `.py` (loaded once per absolute path) or a dotted
    module name. FileNotFoundError / ValueError name what could not be loaded."""
    if target.endswith(".py"):
        path = os.path.abspath(target)
        if not os.path.isfile(path):
            raise UserFileNotFoundError(f"no file {target}")
        name = "cidjax_user_" + os.path.splitext(os.path.basename(path))[0]
        loaded = sys.modules.get(name)
        if loaded is not None and getattr(loaded, "__file__", None) == path:
            return loaded
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        try:
            spec.loader.exec_module(module)
        except BaseException:
            del sys.modules[name]
            raise
        return module
    try:
        return importlib.import_module(target)
    except ModuleNotFoundError as error:
        raise UserError(f"cannot import {target} ({error})") from None


def import_plugins(targets: list[str]) -> None:
    """Import each plugin (a `.py` file or a module name) in order; errors name the plugin."""
    for target in targets:
        if not isinstance(target, str) or not target:
            raise UserError(f"plugins must be file paths or module names, got {target!r}")
        try:
            import_user_module(target)
        except (FileNotFoundError, ValueError) as error:
            raise type(error)(f"plugin {target!r}: {error}") from None
