"""The video and camera sheets against their schemas: parsing, defaults and short messages that
name the sheet, the row, the column and what is wrong."""

from pathlib import Path

import pytest
import yaml

from endodepth.sheets import SheetError, read_sheet

SCHEMAS = Path(__file__).resolve().parents[1] / "workflow/schemas"
VIDEOS = yaml.safe_load((SCHEMAS / "videos.schema.yaml").read_text())
CAMERAS = yaml.safe_load((SCHEMAS / "cameras.schema.yaml").read_text())


def write(path: Path, rows: list[list[str]]) -> Path:
    path.write_text("".join("\t".join(row) + "\n" for row in rows))
    return path


def test_cells_are_parsed_and_defaults_filled(tmp_path):
    sheet = read_sheet(
        write(
            tmp_path / "videos.tsv",
            [
                ["video", "patient", "camera", "video_file", "start", "end", "role"],
                ["a", "p1", "cam", "data/a", "", "", ""],
                ["# a comment line"],
                ["b", "p2", "cam", "data/b.mp4", "10", "50", "inference"],
            ],
        ),
        VIDEOS,
        "videos",
    )
    assert list(sheet.index) == ["a", "b"]
    assert sheet.loc["a", ["start", "end", "stride", "role"]].tolist() == [0, None, 1, "train"]
    assert sheet.loc["b", ["start", "end", "role"]].tolist() == [10, 50, "inference"]
    assert sheet.loc["a", "ct_surface"] is None


def test_problems_name_row_column_and_cause_in_one_line_each(tmp_path):
    path = write(
        tmp_path / "cameras.tsv",
        [
            ["camera", "calibration", "board_columns", "board_rows", "square_mm", "intrinsics"],
            ["s1", "data/calib.mp4", "9", "six", "2", ""],
            ["s2", "data/calib", "9", "", "2", ""],
            ["s 3", "", "", "", "", "data/s3.yaml"],
            ["s4", "", "", "", "-1", "data/s4.yaml"],
        ],
    )
    with pytest.raises(SheetError) as error:
        read_sheet(path, CAMERAS, "cameras")
    lines = str(error.value).splitlines()
    assert lines[0] == f"sheet {path} is invalid; fix these cells:"
    assert len(lines) == 5
    assert "row 1 (camera s1), column board_rows: 'six' is not of type 'integer'" in lines[1]
    assert "row 2 (camera s2), column board_rows: is required" in lines[2]
    assert "row 3 (camera s 3), column camera: 's 3' does not match" in lines[3]
    assert "row 4 (camera s4), column square_mm: -1.0 is less than or equal to" in lines[4]


def test_unknown_and_missing_columns_are_named(tmp_path):
    old = [["video", "patient", "camera", "calibration_video", "video_file"]]
    with pytest.raises(SheetError, match=r"unknown column\(s\) \['calibration_video'\]"):
        read_sheet(write(tmp_path / "old.tsv", old), VIDEOS, "videos")
    with pytest.raises(SheetError, match=r"missing column\(s\) \['video_file'\]"):
        read_sheet(write(tmp_path / "short.tsv", [["video", "patient", "camera"]]), VIDEOS, "v")
    with pytest.raises(SheetError, match=r"config key `videos`\) does not exist"):
        read_sheet(tmp_path / "none.tsv", VIDEOS, "videos")
    rows = [
        ["video", "patient", "camera", "video_file"],
        ["a", "p", "c", "f"],
        ["a", "p", "c", "g"],
    ]
    with pytest.raises(SheetError, match=r"ids must be unique; repeated: \['a'\]"):
        read_sheet(write(tmp_path / "twice.tsv", rows), VIDEOS, "videos")
