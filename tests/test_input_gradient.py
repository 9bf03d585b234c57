"""The frozen MLP's written-out input gradient is autograd's, bit for bit, and steps aside otherwise."""

import numpy as np
import pytest
import torch
from torch import nn

from amorsyn.nn.input_gradient import input_gradient_map
from amorsyn.nn.nets import frozen, frozen_float64, inputs_in_model_dtype, standardized_mlp


def _surrogate(seed: int = 0) -> nn.Module:
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0.8, 1.2, (64, 12)), rng.normal(size=(64, 7, 2))
    torch.manual_seed(seed)
    return standardized_mlp((12,), (7, 2), (16, 32, 16), x=x, y=y)


def test_values_and_input_gradients_equal_autograds_bit_for_bit():
    module = frozen_float64(_surrogate())
    module.register_forward_pre_hook(inputs_in_model_dtype)  # as loaded checkpoints carry
    fast = input_gradient_map(module)
    assert fast is not None
    rng = np.random.default_rng(1)
    offset = torch.as_tensor(rng.normal(size=(1, 7, 2)))
    for n in (1, 3):
        for _ in range(20):
            theta = torch.as_tensor(rng.uniform(0.5, 1.5, (n, 12)))
            weights = torch.as_tensor(rng.normal(size=(n, 7, 2)))
            a = theta.clone().requires_grad_(True)
            (grad_a,) = torch.autograd.grad(((module(a) + offset) * weights).sum(), a)
            u, backward = fast.plus(offset).vjp(theta)
            assert torch.equal(u, (module(theta) + offset).detach())
            assert torch.equal(backward(weights), grad_a)
            b = theta.clone().requires_grad_(True)  # as one recorded operation
            (grad_b,) = torch.autograd.grad((fast(b) * weights).sum(), b)
            (grad_c,) = torch.autograd.grad((module(a) * weights).sum(), a)
            assert torch.equal(grad_b, grad_c)


def test_gradient_is_the_networks_derivative():
    fast = input_gradient_map(frozen_float64(_surrogate(2)))
    assert fast is not None
    theta = torch.full((1, 12), 1.0, dtype=torch.float64) + 0.01 * torch.arange(12.0, dtype=torch.float64)
    direction = torch.linspace(-1, 1, 12, dtype=torch.float64)[None]
    weights = torch.ones(1, 7, 2, dtype=torch.float64)
    _, backward = fast.vjp(theta)
    h = 1e-6
    plus, _ = fast.vjp(theta + h * direction)
    minus, _ = fast.vjp(theta - h * direction)
    numeric = float(((plus - minus) * weights).sum()) / (2 * h)
    assert float((backward(weights) * direction).sum()) == pytest.approx(numeric, rel=1e-6)


def test_other_modules_are_left_to_autograd():
    float32 = frozen(_surrogate())
    assert input_gradient_map(float32) is None  # not float64
    trainable = _surrogate().double()
    assert input_gradient_map(trainable) is None  # parameters still train
    hooked = frozen_float64(_surrogate())
    hooked[2].register_forward_hook(lambda module, args, out: out * 2)
    assert input_gradient_map(hooked) is None
    tanh = frozen(standardized_mlp((3,), (2,), (4,), activation=nn.Tanh).double())
    assert input_gradient_map(tanh) is None


def test_float64_copy_is_kept_until_the_module_changes():
    module = frozen(_surrogate())
    first = frozen_float64(module)
    assert frozen_float64(module) is first
    with torch.no_grad():
        next(module.parameters()).add_(1.0)  # trained on in place: a fresh copy
    second = frozen_float64(module)
    assert second is not first
    assert torch.equal(next(second.parameters()), next(module.parameters()).double())
