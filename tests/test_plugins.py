"""Loading the user's own code: a file once per path, a module by name, clear errors."""

import pytest

from cidjax.plugins import import_plugins, import_user_module


def test_a_file_is_loaded_once_per_path(tmp_path):
    path = tmp_path / "counter_plugin.py"
    path.write_text("VALUE = 41 + 1\n")
    first = import_user_module(str(path))
    assert first.VALUE == 42
    assert import_user_module(str(path)) is first
    assert import_user_module("json").dumps([1]) == "[1]"


def test_bad_plugins_are_named(tmp_path):
    with pytest.raises(ValueError, match="plugins must be file paths or module names, got 3"):
        import_plugins([3])
    with pytest.raises(ValueError, match="plugin 'no_such_module_xyz': cannot import"):
        import_plugins(["no_such_module_xyz"])
    with pytest.raises(FileNotFoundError, match="plugin '.*gone.py': no file"):
        import_plugins([str(tmp_path / "gone.py")])
    broken = tmp_path / "broken_plugin.py"
    broken.write_text("raise RuntimeError('plugin failed on import')\n")
    with pytest.raises(RuntimeError, match="plugin failed on import"):
        import_plugins([str(broken)])
    with pytest.raises(RuntimeError):  # not half-registered: a retry runs it again
        import_plugins([str(broken)])
