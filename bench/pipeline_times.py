"""Per-rule wall and CPU times of a pipeline run, from Snakemake's benchmark files.

    python bench/pipeline_times.py [benchmarks]

Reads every ``benchmarks/<rule>/**.tsv`` written by the rules' ``benchmark:`` directive and
prints one line per rule: jobs, total and largest wall seconds, total CPU seconds.
"""

import sys
from pathlib import Path

import pandas as pd


def rule_times(root: Path) -> pd.DataFrame:
    rows = []
    for path in sorted(root.glob("*/**/*.tsv")):
        table = pd.read_csv(path, sep="\t")
        rule = path.relative_to(root).parts[0]
        rows.append({"rule": rule, "job": path.stem, "wall_s": table["s"].iloc[-1]})
        rows[-1]["cpu_s"] = table["cpu_time"].iloc[-1]
    jobs = pd.DataFrame(rows)
    return jobs.groupby("rule", sort=False).agg(
        jobs=("job", "count"),
        wall_s=("wall_s", "sum"),
        max_wall_s=("wall_s", "max"),
        cpu_s=("cpu_s", "sum"),
    )


if __name__ == "__main__":
    root = Path(sys.argv[1] if len(sys.argv) > 1 else "benchmarks")
    times = rule_times(root)
    print(times.round(1).to_string())
    print(f"total wall {times['wall_s'].sum():.0f} s, cpu {times['cpu_s'].sum():.0f} s")
