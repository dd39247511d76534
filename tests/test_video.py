"""Video and frame-folder reading, segments, writing: round trip through the lossy codec, clear
errors on bad files, folders and segments."""

import cv2
import numpy as np
import pytest

from endodepth.video import iter_frames, read_frames, write_video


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


def write_folder(folder, indices, size=(40, 48)):
    """Frames whose red value is their index, saved as lossless PNGs named ``frame_<index>``."""
    folder.mkdir()
    for index in indices:
        image = np.zeros((*size, 3), np.uint8)
        image[..., 2] = index  # BGR on disk: red channel
        cv2.imwrite(str(folder / f"frame_{index}.png"), image)


def test_frame_folder_is_read_in_the_order_of_the_numbers_in_the_names(tmp_path):
    write_folder(tmp_path / "frames", [3, 10, 2, 25, 7])
    cv2.imwrite(str(tmp_path / "frames/mask.png"), np.zeros((40, 48), np.uint8))  # not a frame
    indices, frames = zip(*iter_frames(tmp_path / "frames"), strict=True)
    assert list(indices) == [2, 3, 7, 10, 25]
    assert [frame[0, 0, 0] for frame in frames] == [2, 3, 7, 10, 25]  # RGB, the red value
    assert read_frames(tmp_path / "frames").shape == (5, 40, 48, 3)


def test_segments_of_a_folder_and_of_a_video_keep_the_source_indices(tmp_path):
    write_folder(tmp_path / "frames", range(100, 120))
    taken = [i for i, _ in iter_frames(tmp_path / "frames", start=103, end=112, stride=3)]
    assert taken == [103, 106, 109]  # start inclusive, end exclusive
    frames = np.zeros((12, 32, 32, 3), np.uint8)
    for index in range(12):
        frames[index] = 20 * index
    write_video(tmp_path / "clip.mp4", frames, fps=10)
    segment = list(iter_frames(tmp_path / "clip.mp4", start=2, end=12, stride=4))
    assert [i for i, _ in segment] == [2, 6, 10]
    assert [round(f.mean() / 20) for _, f in segment] == [2, 6, 10]


@pytest.mark.parametrize(
    "start, end",
    [(20, None), (5, 40), (0, 13)],  # past the end; end beyond the last frame (11) + 1
)
def test_a_segment_outside_the_video_is_named(tmp_path, start, end):
    write_video(tmp_path / "clip.mp4", np.zeros((12, 32, 32, 3), np.uint8), fps=10)
    with pytest.raises(ValueError, match=r"clip\.mp4: segment .* outside its frames 0\.\.11"):
        list(iter_frames(tmp_path / "clip.mp4", start, end))
    write_folder(tmp_path / "frames", range(12))
    with pytest.raises(ValueError, match=r"frames: segment .* outside its frames 0\.\.11"):
        list(iter_frames(tmp_path / "frames", start, end))


def test_bad_frame_folders_are_named(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty/notes.txt").write_text("no frames here")
    with pytest.raises(ValueError, match=r"empty holds no \.png or \.jpg image"):
        list(iter_frames(tmp_path / "empty"))
    write_folder(tmp_path / "mixed", [1, 2])
    cv2.imwrite(str(tmp_path / "mixed/frame_3.png"), np.zeros((40, 50, 3), np.uint8))
    with pytest.raises(
        ValueError, match=r"frame_3\.png is 50x40 but the frames before it are 48x40"
    ):
        list(iter_frames(tmp_path / "mixed"))
    with pytest.raises(ValueError, match="stride"):
        list(iter_frames(tmp_path / "mixed", stride=0))
