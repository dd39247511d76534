"""Benchmark of the synthetic dataset generator (docs/synthetic.md).

Generates one subject with the default config into a temporary folder on one core and prints the
seconds of each part (anatomy, texture, rendering, encoding, calibration video, landmarks,
truth, contact sheet), frames per second and the size of the files.

    OMP_NUM_THREADS=1 python bench/synthesize.py [subject]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import yaml  # noqa: E402

from endodepth.synthetic.dataset import SyntheticOptions, synthesize_subject  # noqa: E402


def main() -> None:
    subject = sys.argv[1] if len(sys.argv) > 1 else "patient1"
    config_file = yaml.safe_load(
        (Path(__file__).resolve().parents[1] / "config/config.yaml").read_text()
    )
    config = SyntheticOptions.from_config(config_file["synthetic"])
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        seconds = synthesize_subject(subject, config, folder)
        total = time.perf_counter() - start
        sizes = {
            p.relative_to(folder): p.stat().st_size for p in Path(folder).rglob("*") if p.is_file()
        }
    print(
        f"{subject}: {config.frames} frames {config.width}x{config.height}, "
        f"{config.calibration_frames} calibration frames; {total:.1f} s in all"
    )
    for part, value in seconds.items():
        print(f"  {part:<18} {value:6.2f} s")
    print(f"  video rendering {config.frames / seconds['render video']:.1f} frames/s")
    print(
        f"  files {sum(sizes.values()) / 1e6:.1f} MB: "
        + ", ".join(f"{name} {size / 1e6:.2f} MB" for name, size in sorted(sizes.items()))
    )


if __name__ == "__main__":
    main()
