"""stabilize: a --control-rate that cannot run as asked is said, not silently changed."""

import json

from steadyaim.cli import main


def test_control_rate_rounding_is_reported(capsys):
    assert main(["stabilize", "--wind", "weak", "--duration", "0.5", "--control-rate", "1250",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["pipelines"]["closed_loop"]["control_rate_hz"] == 1200.0
    assert any("running at 1200 Hz" in w for w in d["warnings"])


def test_exact_control_rate_has_no_warning(capsys):
    assert main(["stabilize", "--wind", "weak", "--duration", "0.5", "--control-rate", "1000"]) == 0
    assert "warning" not in capsys.readouterr().err
