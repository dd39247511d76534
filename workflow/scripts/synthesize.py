"""Rule synthesize: one synthetic subject (see docs/synthetic.md)."""

import logging
from pathlib import Path

from endodepth.rule_log import log_to
from endodepth.synthetic.checkerboard import Board
from endodepth.synthetic.dataset import OUTPUTS, SyntheticConfig, synthesize_subject

log_to(snakemake.log[0])
folder = Path(snakemake.output.video).parent
expected = {folder / name for name in OUTPUTS} | {folder / "truth"}
declared = {Path(path) for path in snakemake.output}
if declared != expected:
    raise ValueError(
        f"rule synthesize must declare {sorted(map(str, expected))}, got {sorted(map(str, declared))}"
    )
board = snakemake.params.board
try:
    synthesize_subject(
        snakemake.wildcards.subject,
        SyntheticConfig.from_mapping(dict(snakemake.params.synthetic)),
        Board(tuple(board["inner_corners"]), float(board["square_mm"])),
        folder,
    )
except Exception:
    logging.exception("synthesis of %s failed", snakemake.wildcards.subject)
    raise
