"""Rule sfm_figure: the PNG of one video's SfM (camera path, sparse cloud, sparse depth)."""

from pathlib import Path

import pandas as pd

from endodepth.atomic import atomic_path
from endodepth.rule_log import log_to
from endodepth.training_data.sfm import read_model
from endodepth.training_data.sfm_figure import sfm_figure
from endodepth.training_data.undistortion import read_undistorted

log_to(snakemake.log[0], f"SfM figure of {snakemake.input.model}")
quality = pd.read_csv(snakemake.input.quality, sep="\t", keep_default_na=False)
with atomic_path(snakemake.output[0]) as path:
    sfm_figure(
        read_model(snakemake.input.model),
        read_undistorted(snakemake.input.undistorted).read_image,
        quality[quality["chosen"]].iloc[0],
        Path(path),
        title=snakemake.wildcards.video,
    )
