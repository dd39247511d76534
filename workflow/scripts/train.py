"""Rule train: Siamese training of one fold, resuming from its last checkpoint.

The body runs only as the main script: the spawned data-loader workers import this file again
(as ``__mp_main__``, without the ``snakemake`` object).
"""

from pathlib import Path

import torch

from endodepth.atomic import exclusive_job
from endodepth.learning.model import ModelOptions
from endodepth.learning.training import TrainingOptions, TrainingOutputs, train
from endodepth.rule_log import log_to


def main() -> None:
    log_to(snakemake.log[0], f"training of fold {snakemake.wildcards.patient}")
    torch.set_num_threads(snakemake.threads)
    fold = Path(snakemake.output.model).parent
    outputs = TrainingOutputs(
        model=Path(snakemake.output.model),
        curves_csv=Path(snakemake.output.curves_csv),
        curves_png=Path(snakemake.output.curves_png),
        checkpoint=fold / "checkpoints" / "last.pt",
        best_checkpoint=fold / "checkpoints" / "best.pt",
    )
    with exclusive_job(outputs.model):
        train(
            TrainingOptions.from_config(snakemake.params.training),
            ModelOptions.from_config(snakemake.params.model),
            snakemake.input.training,
            snakemake.input.validation,
            outputs,
        )


if __name__ == "__main__":
    main()
