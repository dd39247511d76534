# ../shared/data/real_sinus_dev (the authors' camera_intrinsics_per_view), frames undistorted
width: 1920
height: 1080
fx: 677.171
fy: 677.171
cx: 872.127
cy: 471.918
distortion: [0, 0, 0, 0, 0]
