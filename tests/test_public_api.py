"""Meta-tests: every exported name resolves and is documented; every command has help."""

import inspect

import pytest

import steadyaim
from steadyaim.cli import COMMANDS, main


@pytest.mark.parametrize("name", steadyaim.__all__)
def test_exported_name_resolves_and_is_documented(name):
    obj = getattr(steadyaim, name)
    if inspect.isfunction(obj) or inspect.isclass(obj):
        assert inspect.getdoc(obj), f"steadyaim.{name} has no docstring"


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
