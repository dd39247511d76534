"""Rule sfm_matches: the sequential matches of one video's SfM features, verified, in a copy of
its features database.

COLMAP's own log (glog, on stderr) is sent to the rule's log file. The body runs only as the
main script: the matching processes import this file again (as ``__mp_main__``, without the
``snakemake`` object).
"""

from endodepth.atomic import exclusive_job
from endodepth.rule_log import log_to
from endodepth.training_data.sfm import SfmOptions, match_features


def main() -> None:
    log_to(snakemake.log[0], f"SfM matches of {snakemake.input[0]}", stderr=True)
    with exclusive_job(snakemake.output[0]):
        match_features(
            snakemake.input[0],
            snakemake.output[0],
            SfmOptions.from_config(snakemake.params.sfm),
            threads=snakemake.threads,
        )


if __name__ == "__main__":
    main()
