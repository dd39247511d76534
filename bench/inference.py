"""Frames per second of inference (:mod:`endodepth.inference`) on this machine's CPU.

Times, on frames of a given size (default: the synthetic videos' 320x288) and the network grid
of the config (``sparse_data``, default 128x96) with the config's network (``model``; untrained
unless ``--model`` names a ``model.pt``: the weights do not change the time):

- ``predict_depth``: one frame at a time from Python, crop/resize and the depth brought back to
  the frame's grid included;
- ``predict_depths``: the network alone on network-grid frames, in batches of
  ``inference.batch_size`` (what the ``infer`` rule runs before writing the files).

    python bench/inference.py --frames 40 --threads 2
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch
import yaml

from endodepth.camera import Camera
from endodepth.inference import InferenceOptions, network_view, predict_depth, predict_depths
from endodepth.learning.model import FCDenseNet, ModelOptions, load_model
from endodepth.training_data.sparse_data import SparseDataOptions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, default=Path("config/config.yaml"))
    parser.add_argument("--model", type=Path, default=None)
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--size", type=int, nargs=2, default=[320, 288], help="width height")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    config = yaml.safe_load(args.config.read_text())
    options = InferenceOptions.from_config(config.get("inference", {}))
    height, width = options.grid(SparseDataOptions.from_config(config["sparse_data"]))
    if args.model is None:
        model = FCDenseNet(ModelOptions.from_config(config["model"])).eval()
    else:
        model = load_model(args.model)
    frame_w, frame_h = args.size
    f, centre = 0.55 * frame_w, (frame_w / 2 - 0.5, frame_h / 2 - 0.5)
    camera = Camera(frame_w, frame_h, f, f, *centre, fov_centre=centre, fov_radius=0.55 * frame_h)
    rng = np.random.default_rng(0)
    images = rng.integers(0, 256, (args.frames, frame_h, frame_w, 3), dtype=np.uint8)
    predict_depth(model, images[0], camera, height=height, width=width)  # warm-up
    start = time.perf_counter()
    for image in images:
        predict_depth(model, image, camera, height=height, width=width)
    single = args.frames / (time.perf_counter() - start)
    view = network_view(camera, None, height, width)
    inputs = np.stack([view.network_image(image) for image in images])
    start = time.perf_counter()
    predict_depths(model, inputs, options.batch_size)
    batched = args.frames / (time.perf_counter() - start)
    print(f"frames {frame_w}x{frame_h}, network grid {width}x{height}, "
          f"{args.threads} threads, {args.frames} frames")  # fmt: skip
    print(f"predict_depth, one frame at a time: {single:.1f} frames/s")
    print(f"predict_depths, batches of {options.batch_size}: {batched:.1f} frames/s")


if __name__ == "__main__":
    main()
