"""From video to training data (paper, "Data Preprocessing" and "Training Data").

Stages in order: :mod:`calibration` (checkerboard -> intrinsics), :mod:`undistortion`
(frames on a pinhole grid, field-of-view mask), :mod:`sfm` (COLMAP through pycolmap),
:mod:`point_filter` (outlier flags), :mod:`visibility` (visibility smoothing),
:mod:`sparse_data` (crop, resize, observations) and :mod:`sparse_video`, the one reader and
writer of the sparse-form data that learning and evaluation read.
"""
