"""FC-DenseNet: the authors' FC-DenseNet57 size, the paper's layer types, shapes, loading."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from endodepth.learning.model import (
    FCDenseNet,
    ModelOptions,
    load_model,
    parameter_count,
    save_model,
    to_network_input,
)

SMALL = ModelOptions(
    first_channels=8, growth=4, down_layers=(2, 2), bottleneck_layers=2, up_layers=(2, 2)
)


def test_default_is_the_authors_fc_densenet57() -> None:
    # The authors' code reports about 1.37 M parameters for this configuration.
    assert abs(parameter_count(FCDenseNet()) - 1.37e6) < 0.01e6


def test_layers_are_the_papers() -> None:
    model = FCDenseNet()
    modules = list(model.modules())
    assert not any(isinstance(m, nn.ConvTranspose2d | nn.Dropout) for m in modules)
    upsamples = [m for m in modules if isinstance(m, nn.Upsample)]
    assert len(upsamples) == 5 and all(m.mode == "nearest" for m in upsamples)
    assert model.first_conv.out_channels == 48 and model.final_conv.out_channels == 1
    first_layer = model.down_blocks[0].layers[0]
    assert [type(m) for m in first_layer] == [nn.BatchNorm2d, nn.ReLU, nn.Conv2d]
    assert first_layer[2].kernel_size == (3, 3) and first_layer[2].out_channels == 12


def test_output_shape_and_activation() -> None:
    torch.manual_seed(0)
    image = torch.randn(2, 3, 32, 48)
    linear = FCDenseNet(SMALL).eval()
    absolute = FCDenseNet(ModelOptions(**{**SMALL.to_dict(), "output": "abs"})).eval()
    assert linear(image).min() > 0  # the final bias starts at 1
    torch.nn.init.constant_(linear.final_conv.bias, 0.0)
    absolute.load_state_dict(linear.state_dict())
    depth = linear(image)
    assert depth.shape == (2, 1, 32, 48)
    assert (depth < 0).any()
    torch.testing.assert_close(absolute(image), depth.abs())
    disparity = FCDenseNet(ModelOptions(**{**SMALL.to_dict(), "output": "disparity"})).eval()
    disparity.load_state_dict(linear.state_dict())
    expected = 1.0 / (0.01 + 9.99 * torch.sigmoid(depth))
    torch.testing.assert_close(disparity(image), expected)
    torch.nn.init.constant_(disparity.final_conv.bias, 1e3)
    torch.nn.init.zeros_(disparity.final_conv.weight)
    assert disparity(image).min().item() == pytest.approx(0.1, rel=1e-4)


def test_rejects_sizes_the_network_cannot_halve() -> None:
    with pytest.raises(ValueError, match="divisible by 4"):
        FCDenseNet(SMALL)(torch.zeros(1, 3, 30, 48))


def test_saved_model_loads_with_weights_only(tmp_path) -> None:
    model = FCDenseNet(SMALL)
    path = tmp_path / "model.pt"
    save_model(model, path)
    loaded = load_model(path)
    image = torch.randn(1, 3, 16, 16)
    torch.testing.assert_close(loaded(image), model.eval()(image))


def test_network_input_range() -> None:
    frames = torch.tensor([[[[0, 255, 127]]]], dtype=torch.uint8)
    x = to_network_input(frames.numpy())
    assert x.shape == (1, 3, 1, 1)
    torch.testing.assert_close(x.flatten(), torch.tensor([-1.0, 1.0, 127 / 127.5 - 1]))
