"""The monocular depth network: FC-DenseNet (paper, "Monocular Depth Estimation").

A fully convolutional DenseNet (Jegou et al., "The One Hundred Layers Tiramisu", 2017) with the
paper's changes: one output channel, a linear final activation (``abs`` as in the authors' code is
an option, and ``disparity``, the photometric baselines' sigmoid disparity: depth
``1 / (0.01 + 9.99 sigmoid(x))``, between 0.1 and 100 as in monodepth2) and transition up by nearest-neighbour x2 upsampling followed by a 3x3 convolution
instead of a transposed convolution. The default configuration is the authors' "FC-DenseNet57":
five down and five up dense blocks of four BN-ReLU-Conv3x3 layers, a four-layer bottleneck,
growth rate 12, a first convolution of 48 channels, no dropout (about 1.37 M parameters).

The final convolution's bias starts at 1 so that the untrained network predicts a positive,
nearly constant depth: a linear output around 0 makes the Depth Scaling layer's ratio
(eq. 6) explode at the start of training (the paper does not say how it initialises).
"""

from __future__ import annotations

import pickle
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
import torch
from torch import nn

from endodepth.atomic import atomic_path
from endodepth.options import StageOptions

__all__ = [
    "FCDenseNet",
    "ModelFileError",
    "ModelOptions",
    "load_model",
    "model_state",
    "parameter_count",
    "save_model",
    "size_divisor",
    "to_network_input",
]


OUTPUTS = ("linear", "abs", "disparity")
MIN_DISPARITY, MAX_DISPARITY = 0.01, 10.0  # depth 100 to 0.1 (monodepth2's range)


def size_divisor(down_blocks: int) -> int:
    """Height and width of an FC-DenseNet input must be multiples of this: each of the
    ``down_blocks`` transitions down halves the grid."""
    return 2**down_blocks


@dataclass(frozen=True)
class ModelOptions(StageOptions):
    """Architecture of :class:`FCDenseNet` (config section ``model``, see the schema)."""

    section: ClassVar[str] = "model"

    first_channels: int = 48
    growth: int = 12
    down_layers: tuple[int, ...] = (4, 4, 4, 4, 4)
    bottleneck_layers: int = 4
    up_layers: tuple[int, ...] = field(default=(4, 4, 4, 4, 4))
    output: Literal["linear", "abs", "disparity"] = "linear"

    def __post_init__(self) -> None:
        if len(self.down_layers) != len(self.up_layers):
            raise ValueError(
                f"model: down_layers {list(self.down_layers)} and up_layers "
                f"{list(self.up_layers)} need the same number of blocks"
            )
        if self.output not in OUTPUTS:
            raise ValueError(f"model: output must be one of {OUTPUTS}, got {self.output!r}")

    def to_dict(self) -> dict:
        """Plain dict (lists, str, int) that ``torch.load(weights_only=True)`` accepts."""
        values = asdict(self)
        values["down_layers"] = list(self.down_layers)
        values["up_layers"] = list(self.up_layers)
        return values


class DenseLayer(nn.Sequential):
    """BN-ReLU-Conv3x3 producing ``growth`` new feature maps."""

    def __init__(self, in_channels: int, growth: int) -> None:
        super().__init__(
            nn.BatchNorm2d(in_channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(in_channels, growth, kernel_size=3, padding=1),
        )


class DenseBlock(nn.Module):
    """Dense block: each layer sees the concatenation of the block input and earlier layers.

    Returns the input with all new maps (``keep_input``, down path) or the new maps only
    (up path, so that the number of channels does not explode).
    """

    def __init__(self, in_channels: int, growth: int, layers: int, keep_input: bool) -> None:
        super().__init__()
        self.layers = nn.ModuleList(
            DenseLayer(in_channels + i * growth, growth) for i in range(layers)
        )
        self.keep_input = keep_input
        self.out_channels = (in_channels if keep_input else 0) + layers * growth

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        features = [x]
        for layer in self.layers:
            features.append(layer(torch.cat(features, dim=1)))
        return torch.cat(features if self.keep_input else features[1:], dim=1)


class TransitionDown(nn.Sequential):
    """BN-ReLU-Conv1x1-MaxPool2x2."""

    def __init__(self, channels: int) -> None:
        super().__init__(
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
            nn.Conv2d(channels, channels, kernel_size=1),
            nn.MaxPool2d(2),
        )


class TransitionUp(nn.Sequential):
    """Nearest-neighbour x2 upsampling and Conv3x3 (replaces the transposed convolution)."""

    def __init__(self, channels: int) -> None:
        super().__init__(
            nn.Upsample(scale_factor=2, mode="nearest"),
            nn.Conv2d(channels, channels, kernel_size=3, padding=1),
        )


class FCDenseNet(nn.Module):
    """FC-DenseNet depth network: ``image: (B, 3, H, W)`` -> ``depth: (B, 1, H, W)``.

    The depth is correct up to a global scale (paper: Z'_j). ``H`` and ``W`` must be
    multiples of ``2 ** len(config.down_layers)``.

    Example:
        >>> net = FCDenseNet(ModelOptions(down_layers=(2, 2), up_layers=(2, 2), bottleneck_layers=2))
        >>> net(torch.zeros(1, 3, 32, 48)).shape
        torch.Size([1, 1, 32, 48])
    """

    def __init__(self, config: ModelOptions | None = None) -> None:
        super().__init__()
        self.config = config = config or ModelOptions()
        self.first_conv = nn.Conv2d(3, config.first_channels, kernel_size=3, padding=1)
        channels = config.first_channels
        skip_channels = []
        self.down_blocks = nn.ModuleList()
        self.transitions_down = nn.ModuleList()
        for layers in config.down_layers:
            block = DenseBlock(channels, config.growth, layers, keep_input=True)
            channels = block.out_channels
            skip_channels.append(channels)
            self.down_blocks.append(block)
            self.transitions_down.append(TransitionDown(channels))
        self.bottleneck = DenseBlock(channels, config.growth, config.bottleneck_layers, False)
        channels = self.bottleneck.out_channels
        self.transitions_up = nn.ModuleList()
        self.up_blocks = nn.ModuleList()
        for i, layers in enumerate(config.up_layers):
            self.transitions_up.append(TransitionUp(channels))
            last = i == len(config.up_layers) - 1
            block = DenseBlock(channels + skip_channels[-1 - i], config.growth, layers, last)
            channels = block.out_channels
            self.up_blocks.append(block)
        self.final_conv = nn.Conv2d(channels, 1, kernel_size=1)
        nn.init.constant_(self.final_conv.bias, 1.0)

    @property
    def divisor(self) -> int:
        """The input's height and width must be multiples of this."""
        return size_divisor(len(self.config.down_layers))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        if image.ndim != 4 or image.shape[1] != 3:
            raise ValueError(f"FCDenseNet expects image (B, 3, H, W), got {tuple(image.shape)}")
        if image.shape[2] % self.divisor or image.shape[3] % self.divisor:
            raise ValueError(
                f"FCDenseNet with {len(self.config.down_layers)} down blocks needs H and W "
                f"divisible by {self.divisor}, got {tuple(image.shape[2:])}: crop or resize"
            )
        x = self.first_conv(image)
        skips = []
        for block, transition in zip(self.down_blocks, self.transitions_down, strict=True):
            x = block(x)
            skips.append(x)
            x = transition(x)
        x = self.bottleneck(x)
        for transition, block in zip(self.transitions_up, self.up_blocks, strict=True):
            x = block(torch.cat([transition(x), skips.pop()], dim=1))
        depth = self.final_conv(x)
        if self.config.output == "abs":
            return depth.abs()
        if self.config.output == "disparity":
            return 1.0 / (MIN_DISPARITY + (MAX_DISPARITY - MIN_DISPARITY) * torch.sigmoid(depth))
        return depth


def parameter_count(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def to_network_input(images: np.ndarray | torch.Tensor) -> torch.Tensor:
    """Frames ``(N, H, W, 3)`` uint8 RGB -> network input ``(N, 3, H, W)`` float32 in [-1, 1]."""
    images = torch.as_tensor(np.asarray(images))
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != torch.uint8:
        raise ValueError(f"expected (N, H, W, 3) uint8 frames, got {tuple(images.shape)}")
    return images.permute(0, 3, 1, 2).float().div(127.5).sub(1.0)


def model_state(model: FCDenseNet) -> dict:
    """What a ``model.pt`` holds (:func:`load_model` reads it): ``state_dict`` and the
    architecture ``model`` (:meth:`ModelOptions.to_dict`)."""
    return {"state_dict": model.state_dict(), "model": model.config.to_dict()}


def save_model(model: FCDenseNet, path: str | Path) -> None:
    """Write ``model`` to ``path`` as a ``model.pt`` (:func:`model_state`), under a temporary
    name renamed when complete; e.g. a model trained elsewhere for ``infer``."""
    with atomic_path(path) as partial:
        torch.save(model_state(model), partial)


class ModelFileError(ValueError):
    """A ``model.pt`` that :func:`load_model` cannot load; the message names the file, what is
    wrong with it and what to do."""


_REMEDY = "use a model.pt written by endodepth's train rule or save_model (delete it to retrain)"


def _read_checkpoint(path: Path, map_location: str | torch.device) -> dict:
    """The dict of ``model.pt`` at ``path`` with its two keys, else :class:`ModelFileError`."""
    if path.stat().st_size == 0:
        raise ModelFileError(f"{path} is empty; {_REMEDY}")
    if not zipfile.is_zipfile(path):
        with open(path, "rb") as file:
            zip_start = file.read(4) == b"PK\x03\x04"
        what = "is truncated (an interrupted copy?)" if zip_start else "is not a PyTorch file"
        raise ModelFileError(f"{path} {what}; {_REMEDY}")
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        raise ModelFileError(
            f"{path} holds Python objects besides weights (e.g. a whole network saved with "
            f"torch.save(model)), which are not loaded; {_REMEDY}"
        ) from None
    except (RuntimeError, EOFError, OSError) as error:
        first_line = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise ModelFileError(f"{path} is damaged ({first_line}); {_REMEDY}") from None
    if not isinstance(checkpoint, dict):
        raise ModelFileError(
            f"{path} holds a {type(checkpoint).__name__}, not a model (a dict of 'state_dict' "
            f"and 'model'); {_REMEDY}"
        )
    missing = [key for key in ("state_dict", "model") if key not in checkpoint]
    if missing:
        if all(isinstance(value, torch.Tensor) for value in checkpoint.values()):
            what = "holds a bare state dict without the architecture (torch.save(state_dict)?)"
        else:
            what = f"lacks the key(s) {missing} of a model.pt"
        raise ModelFileError(f"{path} {what}; {_REMEDY}")
    return checkpoint


def _state_mismatch(expected: dict, found: dict) -> str:
    """One line saying how the state dict ``found`` differs from ``expected`` ("" where not)."""
    missing = [key for key in expected if key not in found]
    unexpected = [key for key in found if key not in expected]
    shapes = [
        f"{key} {tuple(found[key].shape)} in the file, {tuple(expected[key].shape)} expected"
        for key in expected
        if key in found and tuple(found[key].shape) != tuple(expected[key].shape)
    ]
    parts = [
        f"{len(keys)} {kind} (e.g. {keys[0]})"
        for kind, keys in [
            ("keys missing", missing),
            ("keys unexpected", unexpected),
            ("shapes differ", shapes),
        ]
        if keys
    ]
    return "; ".join(parts)


def load_model(path: str | Path, map_location: str | torch.device = "cpu") -> FCDenseNet:
    """Load a trained model written by :func:`save_model` (``model.pt``), in eval mode.

    A file that is empty, truncated, not a PyTorch file, not a ``model.pt`` or whose weights do
    not fit the architecture it names (another architecture or another version of endodepth)
    is a :class:`ModelFileError` naming the file and the cause, in one line."""
    path = Path(path)
    checkpoint = _read_checkpoint(path, map_location)
    try:
        options = ModelOptions.from_config(checkpoint["model"])
    except (TypeError, ValueError) as error:
        raise ModelFileError(
            f"{path}: its architecture cannot be read ({error}); written by another version of "
            f"endodepth? {_REMEDY}"
        ) from None
    model = FCDenseNet(options)
    state = checkpoint["state_dict"]
    if isinstance(state, dict):
        mismatch = _state_mismatch(model.state_dict(), state)
    else:
        mismatch = f"'state_dict' is a {type(state).__name__}"
    if mismatch:
        raise ModelFileError(
            f"{path}: its weights do not fit the architecture it names ({mismatch}): another "
            f"architecture or version of endodepth? {_REMEDY}"
        )
    model.load_state_dict(state)
    return model.eval()
