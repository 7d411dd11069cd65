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
