"""The README's verdict table is what ``pmcal compare planar-5r --trials 500 --seed 0`` prints.

The numbers of the table "Which protocol: what the numbers say" are read from README.md and
compared with a fresh run of the command (its JSON), to the three significant digits the table
gives: a change that moves the verdict fails here until the README says so.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from pmcal.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"
COLUMNS = ("recommended", "divide-and-conquer", "traditional")


def _row(label: str) -> list[float]:
    """The three numbers (metres) of the 5R verdict table's row whose label starts with ``label``."""
    text = README.read_text(encoding="utf-8")
    table = text[text.index("| 5R, 36 poses, 500 trials"):]
    for line in table.splitlines():
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0].startswith(label):
            return [float(re.search(r"[0-9.]+e-?[0-9]+", c).group(0)) for c in cells[1:4]]  # type: ignore[union-attr]
    raise AssertionError(f"README.md: no row {label!r} in the 5R verdict table")


def _agree(readme: float, measured: float) -> bool:
    """``measured`` rounds to the three significant digits printed in the README."""
    return float(f"{measured:.3g}") == pytest.approx(readme, rel=1e-9)


@pytest.mark.slow
def test_readme_verdict_table_is_what_compare_prints(capsys):
    assert main(["compare", "planar-5r", "--trials", "500", "--seed", "0", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    st = doc["strategies"]
    assert set(COLUMNS) <= set(st), sorted(st)
    rows = {
        "workspace RMS after calibration, median": [st[c]["rms_after"]["median"] for c in COLUMNS],
        "workspace RMS, 95th percentile": [st[c]["rms_after"]["p95"] for c in COLUMNS],
        "root mean square of the workspace RMS": [st[c]["rms_after"]["quadratic_mean"] for c in COLUMNS],
        "its Cramér-Rao bound": [st[c]["accuracy_bound"]["predicted_rms"] for c in COLUMNS],
        "held-out RMS on 50 fresh": [st[c]["held_out_rms"]["median"] for c in COLUMNS],
    }
    for label, measured in rows.items():
        readme = _row(label)
        assert all(_agree(r, m) for r, m in zip(readme, measured)), (label, readme, measured)
    # the verdict itself: the recommended protocol has the lowest median and its bound is the lowest
    med = rows["workspace RMS after calibration, median"]
    assert med[0] < min(med[1:])
    assert rows["its Cramér-Rao bound"][0] < min(rows["its Cramér-Rao bound"][1:])
