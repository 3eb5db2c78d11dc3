"""Tests of the PyTorch IMM reference. Run by hand: pytest train/tests
(CI has no torch)."""

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from trajtrack_ref.imm import IMM, ImmConfig, MultiHeadAttention, Normal  # noqa: E402

SMALL = dict(model_dim=16, ff_dim=24, num_heads=4, nz=6, out_mlp_dims=[20, 12], pe_len=16, num_samples=3)


def small_model(variant="trajformer", seed=0):
    torch.manual_seed(seed)
    model = IMM(ImmConfig(variant=variant, **SMALL))
    with torch.no_grad():
        for p in model.parameters():
            p.normal_(0, 0.3)
    return model.eval()


def inputs(b=2):
    g = torch.Generator().manual_seed(1)
    start = torch.randn(b, 1, 2, generator=g) * 30
    steps = torch.randn(b, 1, 2, generator=g) * 0.3
    pre = start + steps * torch.arange(4.0).view(1, 4, 1)
    return pre, torch.randn(b, generator=g)


def test_released_state_dict_matches_spec():
    model = IMM(ImmConfig())
    sd = model.inference_state_dict()
    assert len(sd) == 161
    params = dict(model.named_parameters())

    def count(prefix):
        return sum(p.numel() for n, p in params.items() if n.startswith(prefix))

    assert count("past_encoder.") == 1_187_328
    assert count("future_encoder.") == 1_731_136
    assert count("trajectory_decoder.") == 2_002_242
    assert sd["imm.trajectory_decoder.input_fc.weight"].shape == (256, 36)
    assert sd["imm.past_encoder.pos_encoder.pe"].shape == (200, 1, 256)
    # deepcopy clones: both layers start identical.
    layers = model.trajectory_decoder.tf_decoder.layers
    assert torch.equal(layers[0].linear1.weight, layers[1].linear1.weight)


def test_attention_has_no_causal_mask():
    torch.manual_seed(0)
    attn = MultiHeadAttention(16, 4)
    x = torch.randn(1, 5, 3, 16)
    y = attn(x, x, x)
    x2 = x.clone()
    x2[:, -1] += 1.0
    y2 = attn(x2, x2, x2)
    # Changing the last token changes the first position's output.
    assert not torch.allclose(y[:, 0], y2[:, 0])


def test_eps_zero_equals_mean_and_batch_is_independent():
    model = small_model()
    pre, heading = inputs(3)
    with torch.no_grad():
        mean = model.infer(pre, heading, use_mean=True, sample_num=1)
        zero = model.infer(pre, heading, eps=torch.zeros(3, 1, 6))
        assert torch.allclose(mean, zero)
        eps = torch.randn(3, 2, 6)
        batch = model.infer(pre, heading, eps=eps)
        for i in range(3):
            alone = model.infer(pre[i:i + 1], heading[i:i + 1], eps=eps[i:i + 1])
            assert torch.allclose(alone, batch[i:i + 1], atol=1e-6)
    assert batch.shape == (3, 2, 12, 2)


def first_step_full_and_alone(variant):
    """Step 0 of the full 12-pass output, and of a 1-pass run."""
    model = small_model(variant)
    pre, heading = inputs(1)
    eps = torch.randn(1, 2, 6)
    with torch.no_grad():
        full = model.infer(pre, heading, eps=eps)
        short = IMM(ImmConfig(**{**model.cfg.to_json_dict(), "horizon": 1})).eval()
        short.load_state_dict(model.state_dict())
        first = short.infer(pre, heading, eps=eps)
    return full[:, :, 0], first[:, :, 0]


def test_trajformer_returned_positions_differ_from_fed_back_ones():
    """docs/imm.md §6.1: with no causal mask the last pass rewrites j < 11."""
    full, first = first_step_full_and_alone("trajformer")
    assert not torch.allclose(full, first)


def test_mlp_tokens_do_not_interact():
    full, first = first_step_full_and_alone("mlp")
    assert torch.allclose(full, first, atol=1e-6)


@pytest.mark.parametrize("variant", ["trajformer", "mlp"])
def test_losses_are_finite_and_differentiable(variant):
    model = small_model(variant).train()
    pre, heading = inputs(4)
    fut = pre[:, -1:] + torch.cumsum(torch.full((4, 12, 2), 0.1), dim=1)
    mask = torch.ones(4, 12, dtype=torch.bool)
    losses = model.losses(pre, heading, fut, mask, sample_k=3)
    assert set(losses) == {"mse_loss", "kld_loss", "sample_loss"}
    total = sum(losses.values())
    assert torch.isfinite(total)
    total.backward()
    assert model.encoder.input_fc.weight.grad is not None


def test_kld_is_all_pairs():
    q = Normal(torch.randn(3, 8))
    p = Normal(torch.randn(3, 1, 8))
    kl = q.kl(p)
    assert kl.shape == (3, 3, 4)  # nz = 4 from 8 params
    manual = sum(
        Normal(torch.cat([q.mu[j], q.logvar[j]])).kl(Normal(torch.cat([p.mu[i, 0], p.logvar[i, 0]]))).sum()
        for i in range(3)
        for j in range(3)
    )
    assert torch.allclose(kl.sum(), manual)


def test_decode_gradients_match_a_graph_through_every_pass():
    # decode() runs the passes before the last without autograd: their
    # outputs enter the next pass detached, so the gradients are the same
    # as with the whole loop recorded (a copy of the plain loop below).
    model = small_model().train()
    pre, heading = inputs(3)
    fut = pre[:, -1:] + torch.cumsum(torch.full((3, 12, 2), 0.1), dim=1)
    mask = torch.ones(3, 12, dtype=torch.bool)

    def grads():
        model.zero_grad()
        torch.manual_seed(5)
        losses = model.losses(pre, heading, fut, mask, sample_k=3)
        sum(losses.values()).backward()
        return {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}

    fast = grads()
    dec = model.decoder

    def plain_decode(data, z, sample_num):
        b = z.shape[0]
        sn_last = data["pre_motion_scene_norm"][:, -1:].unsqueeze(2).expand(-1, -1, sample_num, -1)
        z_in = z.reshape(b, 1, sample_num, z.shape[-1])
        hv = data["heading_vec"].unsqueeze(1).expand(-1, sample_num, -1).unsqueeze(1)
        dec_in = torch.cat([sn_last, z_in, hv], dim=-1)
        for _ in range(dec.cfg.horizon):
            seq_out = dec.head(dec.body(data, dec.pos_encoder(dec.input_fc(dec_in)), sample_num)) + sn_last
            dec_in = torch.cat([dec_in, torch.cat([seq_out[:, -1:].detach(), z_in, hv], dim=-1)], dim=1)
        return seq_out

    dec.decode = plain_decode
    try:
        slow = grads()
    finally:
        del dec.decode
    assert fast.keys() == slow.keys() and fast
    for n in fast:
        assert torch.allclose(fast[n], slow[n], rtol=1e-5, atol=1e-7), n


def test_prior_mean_loss_is_the_prior_mean_decode_error_and_trains_it():
    model = small_model()
    pre, heading = inputs(4)
    fut = pre[:, -1:] + torch.cumsum(torch.full((4, 12, 2), 0.1), dim=1)
    mask = torch.ones(4, 12, dtype=torch.bool)
    mask[0, 7:] = False
    with torch.no_grad():
        mean = model.infer(pre, heading, sample_num=1, use_mean=True)[:, 0]
        want = ((mean - fut) * mask.unsqueeze(-1)).pow(2).sum() / 4
        got = model.prior_mean_loss(pre, heading, fut, mask)
    assert torch.allclose(got, want, rtol=1e-6)
    # Twenty Adam steps on it alone lower it (a loss that reached no
    # parameter, or the wrong sign, would not).
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for _ in range(20):
        opt.zero_grad()
        model.prior_mean_loss(pre, heading, fut, mask).backward()
        opt.step()
    with torch.no_grad():
        assert model.prior_mean_loss(pre, heading, fut, mask) < 0.5 * got


def test_prior_mean_loss_step_weights_scale_each_step():
    model = small_model()
    pre, heading = inputs(2)
    fut = pre[:, -1:] + torch.cumsum(torch.full((2, 12, 2), 0.1), dim=1)
    mask = torch.ones(2, 12, dtype=torch.bool)
    weights = torch.ones(12)
    weights[3] += 9.0
    with torch.no_grad():
        mean = model.infer(pre, heading, sample_num=1, use_mean=True)[:, 0]
        err = ((mean - fut) ** 2).sum(-1)  # [B, T]
        want = (err * weights).sum() / 2
        got = model.prior_mean_loss(pre, heading, fut, mask, weights)
        plain = model.prior_mean_loss(pre, heading, fut, mask)
    assert torch.allclose(got, want, rtol=1e-6)
    assert torch.allclose(got - plain, 9.0 * err[:, 3].sum() / 2, rtol=1e-5)


def test_heading_frame_starts_at_constant_velocity_and_round_trips():
    from trajtrack_ref.imm import ModelFrame

    torch.manual_seed(3)
    model = IMM(ImmConfig(frame="heading_residual", **SMALL)).eval()
    pre, heading = inputs(b=3)
    v = pre[:, -1] - pre[:, -2]
    cv = pre[:, -1:] + v[:, None] * torch.arange(1, 13.0).view(1, 12, 1)
    with torch.no_grad():
        out = model.infer(pre, heading, sample_num=2)
    # The untrained decoder outputs 0: every sample is constant velocity.
    torch.testing.assert_close(out, cv[:, None].expand(-1, 2, -1, -1), atol=1e-5, rtol=0)
    # inputs → back is the identity on a future, and the heading input is 0.
    frame = ModelFrame("heading_residual", pre, heading)
    fut = torch.randn(3, 12, 2) * 5 + pre[:, -1:]
    hist, head, fut_in = frame.inputs(pre, heading, fut)
    assert torch.all(head == 0) and torch.allclose(hist[:, -1], torch.zeros(3, 2))
    torch.testing.assert_close(frame.back(fut_in[:, None]), fut[:, None], atol=1e-5, rtol=0)
    # The history's newest step points along x in the heading frame when ψ is its direction.
    along = ModelFrame("heading_residual", pre, torch.atan2(v[:, 1], v[:, 0]))
    assert torch.allclose(along.velocity[:, 1], torch.zeros(3), atol=1e-5)
    assert torch.all(along.velocity[:, 0] > 0)
    with pytest.raises(ValueError):
        IMM(ImmConfig(frame="heading", **SMALL))
