"""Meta-tests: every exported name resolves and is documented; every command has help."""

import importlib
import inspect
from pathlib import Path

import pytest

import steadyaim
from steadyaim.cli import COMMANDS, main


@pytest.mark.parametrize("name", steadyaim.__all__)
def test_exported_name_resolves_and_is_documented(name):
    obj = getattr(steadyaim, name)
    if inspect.isfunction(obj) or inspect.isclass(obj):
        assert inspect.getdoc(obj), f"steadyaim.{name} has no docstring"


@pytest.mark.parametrize("name", sorted(steadyaim._LAZY))
def test_lazy_name_is_the_object_defined_in_its_home_module(name):
    """``_LAZY`` points at real modules (no alias: the module's own name and file are that
    path) which define the name, or at the package around the module that does."""
    home = steadyaim._LAZY[name]
    mod = importlib.import_module(home)
    assert mod.__name__ == home
    rel = Path(mod.__file__).relative_to(Path(steadyaim.__file__).parent.parent)
    assert ".".join(rel.with_suffix("").parts).removesuffix(".__init__") == home
    obj = getattr(steadyaim, name)
    assert obj is getattr(mod, name)
    defined_in = getattr(obj, "__module__", None)
    if defined_in is not None:  # functions and classes say where they are defined
        assert defined_in == home or defined_in.startswith(home + "."), (name, defined_in)


def test_steadyaim_ahrs_is_the_estimation_ahrs_package():
    """``steadyaim.ahrs`` is the public name of :mod:`steadyaim.estimation.ahrs`: the same
    objects under the same ``__all__``, not copies."""
    import steadyaim.ahrs as public
    import steadyaim.estimation.ahrs as home

    assert public.__all__ == home.__all__
    for name in home.__all__:
        assert getattr(public, name) is getattr(home, name), name


def test_importing_steadyaim_leaves_the_import_system_alone():
    """One path per module: steadyaim installs no import hook that would make a second
    name for a module (the pre-layout aliases were removed before any release)."""
    import sys

    hooks = [f for f in sys.meta_path + sys.path_hooks
             if getattr(f, "__module__", type(f).__module__).startswith("steadyaim")]
    assert hooks == []


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    assert "usage: steadyaim" in capsys.readouterr().out


def test_no_command_prints_help_and_exits_2(capsys):
    assert main([]) == 2
    assert "usage" in capsys.readouterr().out


def test_unknown_attribute_raises():
    with pytest.raises(AttributeError):
        steadyaim.no_such_thing  # noqa: B018


def test_broken_pipe_is_quiet():
    """`steadyaim info ... | head -1` must not end in a BrokenPipeError traceback."""
    import subprocess
    import sys

    code = (
        "import sys; from steadyaim.cli import main; "
        "sys.exit(main(['aim', '--attitude', '0,0,0', '--target', '10,5', '--json']))"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE)
    p.stdout.close()  # the reader goes away before anything is written
    err = p.stderr.read().decode()
    p.wait(timeout=120)
    assert "Traceback" not in err and "BrokenPipe" not in err
    assert p.returncode in (0, 141)


@pytest.mark.parametrize(
    "argv",
    [
        ["aim", "--attitude", "-10,0,0", "--target", "-120,-5"],
        ["simulate", "weak", "--duration", "1", "--mount", "-1,0.5,0"],
    ],
)
def test_negative_comma_values_are_values_not_options(argv, capsys):
    assert main(argv) == 0
    assert "expected one argument" not in capsys.readouterr().err
