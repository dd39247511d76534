"""Rule sfm_features: the SIFT features of one undistorted video in a COLMAP database.

COLMAP's own log (glog, on stderr) is sent to the rule's log file.
"""

from endodepth.atomic import exclusive_job
from endodepth.rule_log import log_to
from endodepth.training_data.sfm import SfmOptions, extract_features
from endodepth.training_data.undistortion import read_undistorted

folder = snakemake.input[0]
log_to(snakemake.log[0], f"SfM features of {folder}", stderr=True)
with exclusive_job(snakemake.output[0]):
    undistorted = read_undistorted(folder)
    extract_features(
        undistorted.images,
        undistorted.image_names(),
        undistorted.mask_path,
        undistorted.camera().K,
        snakemake.output[0],
        SfmOptions.from_config(snakemake.params.sfm),
        threads=snakemake.threads,
    )
