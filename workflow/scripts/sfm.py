"""Rule sfm: the checked COLMAP model of one undistorted video and its quality table.

COLMAP's own log (glog, on stderr) is sent to the rule's log file.
"""

from endodepth.atomic import atomic_path, exclusive_job
from endodepth.rule_log import log_to
from endodepth.training_data.sfm import SfmOptions, reconstruct
from endodepth.training_data.undistortion import read_undistorted

folder = snakemake.input.undistorted
log_to(snakemake.log[0], f"SfM of {folder}", stderr=True)
with exclusive_job(snakemake.output.model):
    undistorted = read_undistorted(folder)
    quality = reconstruct(
        snakemake.input.matches,
        undistorted.images,
        undistorted.image_names(),
        snakemake.output.model,
        SfmOptions.from_config(snakemake.params.sfm),
        threads=snakemake.threads,
        source=folder,
    )
    with atomic_path(snakemake.output.quality) as table:
        quality.to_csv(table, sep="\t", index=False)
