"""How much a photometric loss can say on a video: its error at the SfM pose and at no motion.

    python bench/experiments/photometric_floor.py --model results/fold_patient4/model.pt --video cadaver1

For pairs ``--intervals`` frames apart (registered frames of ``<results>/videos/{video}/sparse``;
``--results``: by default the repository's ``results/``) it prints the photometric error (L1, and 0.85 SSIM + 0.15 L1) of frame k warped into frame j
with the SfM pose and the model's depth scaled to the SfM points (eq. 6): the floor a
photometric method could reach with that depth, against the error with no motion (frame k as
it is). Where the floor is near the no-motion error the loss cannot tell poses apart. The
video should be the validation subject (docs/training.md, "Tuning protocol").
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd
import torch
from torch.utils.data import default_collate

from endodepth.learning.layers import DepthScaling
from endodepth.learning.model import load_model
from endodepth.learning.pairs import PairDataset
from endodepth.learning.photometric import PhotometricLoss
from endodepth.training_data.sparse_video import load_sparse_video

ROOT = Path(__file__).resolve().parents[2]


def floor_row(model, video, interval: tuple[int, int], pairs: int, ssim_weight: float) -> dict:
    dataset = PairDataset([video], interval, 10, seed=1, augment=False, targets=True)
    batch = default_collate([dataset[i] for i in range(pairs)])
    with torch.no_grad():
        depth = model(batch["image_j"])
    depth = DepthScaling()(depth, batch["sparse_depth_j"], batch["soft_mask_j"])
    target, source = (batch["target_j"] + 1) / 2, (batch["target_k"] + 1) / 2
    loss = PhotometricLoss(ssim_weight)
    mask, K = batch["fov_mask"], batch["K"]
    at_pose = loss(target, source, mask, depth, K, batch["T_k_from_j"]).mean().item()
    still = loss(target, source, mask, depth, K, torch.eye(4).repeat(pairs, 1, 1)).mean().item()
    return {
        "interval": f"{interval[0]}-{interval[1]}",
        "ssim_weight": ssim_weight,
        "at_sfm_pose": at_pose,
        "no_motion": still,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--video", default="cadaver1")
    parser.add_argument("--intervals", nargs="+", default=["1-2", "2-4", "5-30"])
    parser.add_argument("--pairs", type=int, default=16)
    parser.add_argument("--results", type=Path, default=ROOT / "results")
    arguments = parser.parse_args()
    torch.set_num_threads(1)
    model = load_model(arguments.model)
    video = load_sparse_video(arguments.results / "videos" / arguments.video / "sparse")
    rows = []
    for text in arguments.intervals:
        low, high = (int(v) for v in text.split("-"))
        for ssim_weight in (0.0, 0.85):
            rows.append(floor_row(model, video, (low, high), arguments.pairs, ssim_weight))
    print(pd.DataFrame(rows).to_csv(sep="\t", index=False, float_format="%.4f"), end="")


if __name__ == "__main__":
    main()
