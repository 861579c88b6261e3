"""The networks every algorithm shares (algorithms/common/networks.py), by hand values: the MLP's
layers, the observation normaliser's statistics (all rows seen pooled with its prior, in float64)
and its clipped z-score, a fresh actor's head start (the hover command, a tiny output layer, the
initial std), its reparameterised sample, and the critic's one value per observation."""

from __future__ import annotations

import copy
import math

import torch
from torch import nn

from stabletracker.algorithms.common.networks import Critic, GaussianActor, RunningNorm, mlp
from stabletracker.task import ACT_DIM

HOVER = torch.tensor([0.3, -0.2, 0.1, 0.5])


def _types(net: nn.Sequential) -> list[type]:
    return [type(m) for m in net]


def test_mlp_has_a_layer_norm_after_each_hidden_layer_unless_told_otherwise() -> None:
    net = mlp(3, (5, 4), 2)
    assert _types(net) == [nn.Linear, nn.LayerNorm, nn.ELU, nn.Linear, nn.LayerNorm, nn.ELU, nn.Linear]
    assert [(m.in_features, m.out_features) for m in net if isinstance(m, nn.Linear)] == [(3, 5), (5, 4), (4, 2)]
    assert _types(mlp(3, (5,), 2, layer_norm=False)) == [nn.Linear, nn.ELU, nn.Linear]


def test_running_norm_holds_the_pooled_statistics_of_every_row_in_float64() -> None:
    """Chan's merge, batch after batch, equals pooling every finite row with the prior (weight
    1e-4, mean 0, variance 1), to float64 round-off: the buffers are float64 whatever the rows."""
    norm = RunningNorm(2)
    assert norm.count.item() == 1e-4 and norm.mean.tolist() == [0.0, 0.0] and norm.var.tolist() == [1.0, 1.0]
    a = torch.tensor([[1.0, -2.0], [3.0, 0.5], [0.1, 4.0]], dtype=torch.float64)
    b = torch.tensor([[2.0, 2.0], [float("nan"), 1.0]])  # float32 rows; the non-finite one is skipped
    norm.update(a)
    norm.update(b)
    rows = torch.cat((a, b[:1].double()))
    n, prior = rows.shape[0], 1e-4
    mean = rows.sum(0) / (n + prior)
    var = (prior * 1.0 + (rows * rows).sum(0)) / (n + prior) - mean * mean
    assert norm.mean.dtype == norm.var.dtype == norm.count.dtype == torch.float64
    torch.testing.assert_close(norm.count, torch.tensor(n + prior, dtype=torch.float64), rtol=0, atol=1e-12)
    torch.testing.assert_close(norm.mean, mean, rtol=0, atol=1e-12)
    torch.testing.assert_close(norm.var, var, rtol=0, atol=1e-12)


def test_running_norm_is_the_z_score_clipped_at_10_and_finite_for_a_constant_feature() -> None:
    norm = RunningNorm(3)
    assert norm.clip == 10.0  # = SB3 VecNormalize's clip_obs, which actor_from_sb3 checks against
    norm.mean.copy_(torch.tensor([1.0, -2.0, 0.0], dtype=torch.float64))
    norm.var.copy_(torch.tensor([4.0, 0.25, 0.0], dtype=torch.float64))  # the third never varied
    rows = [[3.0, -1.5, 2e-5], [1.0, -2.0, -3e-5], [1e3, -1e3, 1.0], [-1e3, 1e3, -1.0]]
    # (x - mean) / sqrt(var + 1e-8): std 2, 0.5 and 1e-4; then clipped to [-10, 10]
    expected = torch.tensor([[1.0, 1.0, 0.2], [0.0, 0.0, -0.3], [10.0, -10.0, 10.0], [-10.0, 10.0, -10.0]])
    torch.testing.assert_close(norm(torch.tensor(rows)), expected, rtol=0, atol=1e-5)
    out64 = norm(torch.tensor(rows, dtype=torch.float64))
    assert out64.dtype == torch.float64
    std = [math.sqrt(4.0 + 1e-8), math.sqrt(0.25 + 1e-8), 1e-4]  # float64: the 1e-8 shows
    want = [[2.0 / std[0], 0.5 / std[1], 2e-5 / std[2]], [0.0, 0.0, -3e-5 / std[2]]]
    torch.testing.assert_close(out64[:2], torch.tensor(want, dtype=torch.float64), rtol=0, atol=1e-12)
    assert out64[2:].tolist() == expected[2:].tolist()


def test_a_fresh_actor_flies_the_hover_command_with_a_tiny_output_layer_and_std_0_2() -> None:
    torch.manual_seed(0)
    actor = GaussianActor(18, ACT_DIM, (64, 64), action_bias=HOVER)
    torch.testing.assert_close(actor.action_bias, torch.atanh(HOVER))
    last = actor.net[-1]
    assert last.weight.abs().max() <= 1e-3 and last.weight.min() < -5e-4 and last.weight.max() > 5e-4  # U(-1e-3, 1e-3)
    assert torch.equal(last.bias, torch.zeros(ACT_DIM))
    torch.testing.assert_close(actor.log_std.detach(), torch.full((ACT_DIM,), math.log(0.2)))
    obs = torch.randn(8, 18) * 2
    torch.testing.assert_close(actor(obs), HOVER.expand(8, -1), rtol=0, atol=0.02)
    with torch.no_grad():
        last.weight.zero_()
    torch.testing.assert_close(actor(obs), HOVER.expand(8, -1), rtol=0, atol=1e-6)  # tanh(0 + atanh(hover))
    assert _types(actor.net).count(nn.LayerNorm) == 2
    plain = GaussianActor(18, ACT_DIM, (64, 64), init_std=0.5, layer_norm=False)  # SB3's layout
    assert nn.LayerNorm not in _types(plain.net)
    torch.testing.assert_close(plain.log_std.detach(), torch.full((ACT_DIM,), math.log(0.5)))
    assert torch.equal(plain.action_bias, torch.zeros(ACT_DIM))  # no bias given: the box's centre


def test_the_hover_bias_is_clamped_inside_the_action_box_before_atanh() -> None:
    actor = GaussianActor(18, ACT_DIM, (8,), action_bias=torch.tensor([-1.0, 1.0, -2.0, 0.5]))
    torch.testing.assert_close(actor.action_bias, torch.atanh(torch.tensor([-0.999, 0.999, -0.999, 0.5])))


def test_a_sample_is_tanh_of_mu_plus_sigma_times_the_generators_draw() -> None:
    """sample(obs, g) = tanh(mu + exp(clamp(log_std, -5, 0.5)) * eps), eps the generator's standard
    normal draw of mu's shape and dtype; the global random state is left alone; the gradient reaches
    the log-std where it is not clamped."""
    torch.manual_seed(0)
    actor = GaussianActor(18, ACT_DIM, (16,), action_bias=HOVER)
    with torch.no_grad():
        actor.net[-1].weight.normal_(0.0, 0.3)
        actor.log_std.copy_(torch.tensor([-7.0, -1.0, 0.0, 2.0]))  # sigma e^-5, e^-1, 1, e^0.5
    sigma = torch.tensor([math.exp(-5.0), math.exp(-1.0), 1.0, math.exp(0.5)], dtype=torch.float64)
    for dtype, atol in ((torch.float32, 1e-6), (torch.float64, 1e-12)):
        net = copy.deepcopy(actor).to(dtype)
        obs = torch.randn(5, 18, generator=torch.Generator().manual_seed(1), dtype=dtype)
        state = torch.get_rng_state()
        got = net.sample(obs, torch.Generator().manual_seed(7))
        assert torch.equal(torch.get_rng_state(), state)
        eps = torch.randn(5, ACT_DIM, generator=torch.Generator().manual_seed(7), dtype=dtype)
        want = torch.tanh(net.mean_pre_tanh(obs) + sigma.to(dtype) * eps)
        assert got.dtype == dtype
        torch.testing.assert_close(got, want, rtol=0, atol=atol)
        got.sum().backward()
        grad = net.log_std.grad
        assert grad[0] == 0 and grad[3] == 0 and bool((grad[1:3] != 0).all())


def test_the_critic_gives_one_value_per_observation_whatever_the_batch() -> None:
    torch.manual_seed(0)
    critic = Critic(18, (8, 8))  # by default with LayerNorm, as the actor
    assert _types(critic.net) == [nn.Linear, nn.LayerNorm, nn.ELU, nn.Linear, nn.LayerNorm, nn.ELU, nn.Linear]
    plain = Critic(18, (8,), layer_norm=False)
    assert _types(plain.net) == [nn.Linear, nn.ELU, nn.Linear]
    x = torch.randn(6, 18)
    for c in (critic, plain):
        assert c.net[-1].out_features == 1
        v = c(x)
        assert v.shape == (6,)
        torch.testing.assert_close(v, c.net(x)[:, 0])
        assert c(x[:1]).shape == (1,)  # a batch of one stays a batch
        torch.testing.assert_close(c(x.reshape(2, 3, 18)), v.reshape(2, 3))
