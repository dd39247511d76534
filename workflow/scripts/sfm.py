"""Rule sfm: COLMAP model of one undistorted video and its quality table.

COLMAP's own log (glog, on stderr) is sent to the rule's log file.
"""

from endodepth.atomic import atomic_path
from endodepth.rule_log import log_to
from endodepth.training_data.sfm import SfmOptions, reconstruct
from endodepth.training_data.undistortion import read_undistorted

folder = snakemake.input[0]
log_to(snakemake.log[0], f"SfM of {folder}", stderr=True)
undistorted = read_undistorted(folder)
quality = reconstruct(
    undistorted.images,
    undistorted.image_names(),
    undistorted.mask_path,
    undistorted.camera().K,
    snakemake.output.model,
    SfmOptions.from_config(snakemake.params.sfm),
    threads=snakemake.threads,
    source=folder,
)
with atomic_path(snakemake.output.quality) as table:
    quality.to_csv(table, sep="\t", index=False)
