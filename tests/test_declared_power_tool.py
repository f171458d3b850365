"""tools/declared_power.py (docs/trust.md's table "Where the power ends") judges what it claims:
a right session is not contradicted, one with the floor board 1 % off is, and the table has a
row per case with the counts over its rows."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))

import declared_power  # noqa: E402


def test_rows_and_table():
    right = declared_power.one(30, 700, {})
    wrong = declared_power.one(30, 700, {"phantom": 1.01})
    assert right["case"] == "right" and not right["contradicted"] and right["other_warnings"] == 0
    assert wrong["case"] == "phantom=1.01" and wrong["contradicted"] and not wrong["confident"]
    assert 0.5 < right["floor_board_pct"] < 1.5 and right["detectable_offset_mm"] > 1.0
    rows = [right, {**wrong, "seed": 800}]
    lines = declared_power.table(rows).splitlines()
    assert len(lines) == 2 + 2  # no 20-frame rows: no line for them
    assert lines[2].startswith("| 30 frames, right numbers (1 motions, 1 calibrations) | 0 of 1 |"), lines[2]
    assert lines[3].startswith("| 30 frames, a board 1 % off (1 motions, 1 calibrations) | 1 of 1 |"), lines[3]
