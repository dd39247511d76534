"""Rule synthesize: one synthetic subject (see docs/synthetic.md)."""

from pathlib import Path

from endodepth.atomic import exclusive_job
from endodepth.rule_log import log_to
from endodepth.synthetic.dataset import OUTPUTS, SyntheticOptions, synthesize_subject

log_to(snakemake.log[0], f"synthesis of {snakemake.wildcards.subject}")
with exclusive_job(snakemake.output.video):
    folder = Path(snakemake.output.video).parent
    expected = {folder / name for name in OUTPUTS} | {folder / "truth"}
    declared = {Path(path) for path in snakemake.output}
    if declared != expected:
        raise ValueError(
            f"rule synthesize must declare {sorted(map(str, expected))}, got {sorted(map(str, declared))}"
        )
    synthesize_subject(
        snakemake.wildcards.subject,
        SyntheticOptions.from_config(snakemake.params.synthetic),
        folder,
    )
