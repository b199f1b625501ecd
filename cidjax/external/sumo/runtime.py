"""SUMO from the pip wheels: `SUMO_HOME`, the `libsumo` module and `netconvert`.

`eclipse-sumo` ships the binaries and data (`sumo.SUMO_HOME`), `libsumo` the in-process
simulation. Both come with `pip install 'cidjax[sumo]'`; nothing is downloaded at run
time. libsumo holds one simulation per process, so one `SumoWorld` runs at a time.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path
from types import ModuleType

from cidjax.errors import UserError

INSTALL_HINT = "pip install 'cidjax[sumo]'"
"""What to install for the SUMO world."""


def sumo_home() -> Path:
    """The SUMO installation folder (`$SUMO_HOME`, else the eclipse-sumo wheel's), and
    `SUMO_HOME` set to it. Raises UserError naming the extra when SUMO is missing."""
    try:
        import sumo
    except ImportError as error:
        raise UserError(f"the SUMO world needs the sumo extra: {INSTALL_HINT} ({error})") from None
    home = Path(os.environ.get("SUMO_HOME") or sumo.SUMO_HOME)
    if not (home / "bin").is_dir():
        home = Path(sumo.SUMO_HOME)
    os.environ["SUMO_HOME"] = str(home)
    return home


def import_libsumo() -> ModuleType:
    """The `libsumo` module (SUMO in this process). Raises UserError naming the extra."""
    sumo_home()
    try:
        import libsumo
    except ImportError as error:
        raise UserError(f"the SUMO world needs the sumo extra: {INSTALL_HINT} ({error})") from None
    return libsumo


def sumo_version() -> str:
    """The installed eclipse-sumo version (e.g. "1.28.0")."""
    import importlib.metadata

    try:
        return importlib.metadata.version("eclipse-sumo")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def binary(name: str) -> Path:
    """Path of a SUMO program (`netconvert`, `sumo`) in the installation."""
    path = sumo_home() / "bin" / name
    if not path.exists():
        raise UserError(f"SUMO program {name} not found in {path.parent}; {INSTALL_HINT}")
    return path


def run_netconvert(args: list[str], where: str) -> None:
    """Run netconvert with `args`; its error output becomes a UserError naming `where`."""
    result = subprocess.run(
        [str(binary("netconvert")), *args], capture_output=True, text=True, check=False
    )
    if result.returncode != 0:
        message = " ".join((result.stderr or result.stdout).split())[:500]
        raise UserError(f"SUMO cannot build {where}: netconvert failed: {message}")
