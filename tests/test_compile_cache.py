"""The persistent compilation cache: where it goes, that a second process loads what the
first compiled (same numbers), and that the command line turns it on."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from cidjax import compile_cache

PROBE = """
import jax, jax.numpy as jnp
from cidjax import compile_cache
events = []
jax.monitoring.register_event_listener(lambda name, **kwargs: events.append(name))
folder = compile_cache.enable()
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
y = jax.jit(lambda x: jnp.cumsum(jnp.sin(x) * 3.0))(jnp.arange(7.0))
print(folder, "/jax/compilation_cache/cache_hits" in events, repr(float(y[-1])))
"""


def _run(code_or_args, env_update, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(env_update)
    args = code_or_args if isinstance(code_or_args, list) else ["-c", code_or_args]
    done = subprocess.run(
        [sys.executable, *args], env=env, cwd=tmp_path, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done


@pytest.mark.parametrize("value", ["off", "0", "", "False", " no "])
def test_off_values_turn_the_cache_off(value):
    assert compile_cache.cache_dir({compile_cache.ENV_VAR: value}) is None


def test_cache_folder_resolution(tmp_path):
    assert compile_cache.cache_dir({compile_cache.ENV_VAR: str(tmp_path)}) == tmp_path
    xdg = compile_cache.cache_dir({"XDG_CACHE_HOME": str(tmp_path)}, system="Linux")
    assert xdg == tmp_path / "cidjax" / "xla"
    home = Path.home() / ".cache" / "cidjax" / "xla"
    assert compile_cache.cache_dir({}, system="Linux") == home
    assert compile_cache.cache_dir({}, system="Darwin") is None  # only when asked for
    mac = {compile_cache.ENV_VAR: str(tmp_path)}
    assert compile_cache.cache_dir(mac, system="Darwin") == tmp_path


def test_machine_tag_names_jaxlib_and_the_cpu():
    import platform

    import jaxlib.version

    tag = compile_cache.machine_tag()
    assert tag.startswith(f"jaxlib-{jaxlib.version.__version__}-{platform.machine()}-")
    assert len(tag.rsplit("-", 1)[1]) == 8 and tag == compile_cache.machine_tag()


def test_second_process_loads_the_first_ones_program(tmp_path):
    root = tmp_path / "xla"
    env = {compile_cache.ENV_VAR: str(root)}
    first = _run(PROBE, env, tmp_path).stdout.split()
    second = _run(PROBE, env, tmp_path).stdout.split()
    folder = root / compile_cache.machine_tag()
    assert first[0] == second[0] == str(folder)
    assert first[1] == "False" and second[1] == "True"  # compiled, then loaded
    assert first[2] == second[2]  # the same numbers
    assert any(p.name.endswith("-cache") for p in folder.iterdir())


def test_off_leaves_jax_alone(tmp_path):
    out = _run(PROBE, {compile_cache.ENV_VAR: "off"}, tmp_path).stdout.split()
    assert out[:2] == ["None", "False"]


def test_command_line_turns_it_on_and_survives_a_bad_folder(tmp_path):
    folder = tmp_path / "cli-cache"
    _run(["-m", "cidjax.cli", "scenarios"], {compile_cache.ENV_VAR: str(folder)}, tmp_path)
    assert folder.is_dir()
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    bad = {compile_cache.ENV_VAR: str(blocker / "xla")}
    done = _run(["-m", "cidjax.cli", "scenarios"], bad, tmp_path)
    assert "compilation cache off" in done.stderr
    assert "scenario-1" in done.stdout
