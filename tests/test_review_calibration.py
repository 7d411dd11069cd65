"""Review of issue 5 (calibration): cases a user's own files hit that the author's tests did not."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from steadyaim.calibration import read_calibration_csv
from steadyaim.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "calibrate"


def test_csv_with_a_byte_order_mark_reads_like_without(tmp_path, capsys):
    # spreadsheet programs save "CSV UTF-8" with a BOM in front of the first header name
    src = (EXAMPLES / "paired_synthetic.csv").read_bytes()
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + src)
    plain = read_calibration_csv(EXAMPLES / "paired_synthetic.csv", "paired")
    got = read_calibration_csv(bom, "paired")
    assert set(got) == set(plain)
    for k in plain:
        np.testing.assert_array_equal(got[k], plain[k])
    assert main(["calibrate", str(bom), "--kind", "paired", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["n_used"] == 54 and d["n_nan_skipped"] == 2
