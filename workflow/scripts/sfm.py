"""Rule sfm: COLMAP model of one undistorted video and its quality table.

COLMAP's own log (glog, on stderr) is sent to the rule's log file.
"""

import logging
import os

from endodepth.atomic import atomic_path
from endodepth.training_data.sfm import SfmOptions, reconstruct
from endodepth.training_data.undistortion import read_undistorted

log_file = open(snakemake.log[0], "w")
os.dup2(log_file.fileno(), 2)
logging.basicConfig(stream=log_file, level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
folder = snakemake.input[0]
try:
    undistorted = read_undistorted(folder)
    quality = reconstruct(
        undistorted.images,
        undistorted.image_names(),
        undistorted.mask_path,
        undistorted.K(),
        snakemake.output.model,
        SfmOptions(**snakemake.params.sfm),
        threads=snakemake.threads,
        source=folder,
    )
    with atomic_path(snakemake.output.quality) as table:
        quality.to_csv(table, sep="\t", index=False)
except Exception:
    logging.exception("SfM of %s failed", folder)
    raise
