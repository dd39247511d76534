"""Video reading and writing: round trip through the lossy codec, clear errors on bad files."""

import numpy as np
import pytest

from endodepth.video import read_frames, write_video


def test_round_trip_keeps_size_order_and_colour(tmp_path):
    frames = np.zeros((6, 48, 64, 3), dtype=np.uint8)
    for index in range(6):
        frames[index, :, : 10 * (index + 1)] = (200, 40, 20)  # red bar growing frame by frame
    write_video(tmp_path / "clip.mp4", frames, fps=10)
    decoded = read_frames(tmp_path / "clip.mp4")
    assert decoded.shape == frames.shape and decoded.dtype == np.uint8
    assert np.abs(decoded.astype(int) - frames).mean() < 6
    assert decoded[3, 24, 5, 0] > 150 and decoded[3, 24, 5, 2] < 80  # RGB order, not BGR


def test_writing_is_byte_deterministic(tmp_path):
    frames = np.random.default_rng(0).integers(0, 255, (5, 32, 32, 3), dtype=np.uint8)
    write_video(tmp_path / "a.mp4", frames, fps=25)
    write_video(tmp_path / "b.mp4", frames, fps=25)
    assert (tmp_path / "a.mp4").read_bytes() == (tmp_path / "b.mp4").read_bytes()


def test_missing_empty_and_unreadable_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing.mp4"):
        read_frames(tmp_path / "nothing.mp4")
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(ValueError, match="empty.mp4"):
        read_frames(tmp_path / "empty.mp4")
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all" * 100)
    with pytest.raises(ValueError, match="junk.mp4"):
        read_frames(tmp_path / "junk.mp4")


def test_bad_frames_are_refused(tmp_path):
    with pytest.raises(ValueError, match="uint8"):
        write_video(tmp_path / "x.mp4", [np.zeros((8, 8), dtype=np.float32)], fps=5)
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "y.mp4", [], fps=5)
