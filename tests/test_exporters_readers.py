"""Reading exported files back: malformed files are one-line errors."""

from __future__ import annotations

import pytest

from handeye_opt.errors import RecordingFormatError
from handeye_opt.exporters import read_csv
from handeye_opt.exporters.formats import CSV_COLUMNS


def test_read_csv_of_a_header_without_rows_is_no_data(tmp_path):
    path = tmp_path / "h.csv"
    path.write_text("# T_cam_ecm per frame, opencv camera convention, metres\n" + ",".join(CSV_COLUMNS) + "\n")
    with pytest.raises(RecordingFormatError, match=r"h\.csv: no data rows after the header \(line 2\)"):
        read_csv(path)
