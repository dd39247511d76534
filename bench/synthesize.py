"""Benchmark of the synthetic dataset generator (docs/synthetic.md).

Generates one subject with the ``synthetic`` section of a config (default: config/config.yaml)
into a temporary folder on one core and prints the seconds of each part (anatomy, texture,
rendering, encoding, calibration video, landmarks, truth, contact sheet), frames per second and
the size of the files.

    OMP_NUM_THREADS=1 python bench/synthesize.py [subject] [--config .test/config/config.yaml]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import yaml  # noqa: E402

from endodepth.synthetic.dataset import SyntheticOptions, synthesize_subject  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("subject", nargs="?", default="patient1")
    parser.add_argument("--config", type=Path, default=ROOT / "config" / "config.yaml")
    arguments = parser.parse_args()
    subject = arguments.subject
    config_file = yaml.safe_load(arguments.config.read_text())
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
