"""Review of the core (issue 2): cases a gimbal integrator hits that the first tests missed."""

import json

import pytest

import steadyaim as sa
from steadyaim.cli import main


def run_cli(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_accepts_negative_triples_after_a_space(capsys):
    # "--attitude -10,0,0" was read by argparse as an unknown option
    rc, out, err = run_cli(
        capsys, "aim", "--attitude", "-10,0,0", "--target", "-175,-5", "--mount", "-1,0,0",
        "--json",
    )
    assert rc == 0, err
    d = json.loads(out)
    ref = sa.aim(-10.0, 0.0, 0.0, -175.0, -5.0, mount=(-1.0, 0.0, 0.0), degrees=True)
    assert d["azimuth_deg"] == pytest.approx(ref[0]) == pytest.approx(-164.0)
    assert d["pitch_deg"] == pytest.approx(-5.0)


def test_cli_unknown_option_is_still_an_error(capsys):
    with pytest.raises(SystemExit) as e:  # argparse's own usage error
        main(["aim", "--attitude", "0,0,0", "--target", "5,0", "-x"])
    assert e.value.code == 2
    assert "-x" in capsys.readouterr().err
