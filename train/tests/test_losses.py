"""Loss functions against hand-computed values (train/trajtrack_ref/losses.py)."""

import math
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from trajtrack_ref.imm import Normal  # noqa: E402
from trajtrack_ref.losses import (  # noqa: E402
    RealNVP, RLELoss, gaussian_kl, imm_losses, masked_distance, total_loss)


def identity_flow(loss: RLELoss) -> None:
    """Zero the last layer of every s and t net: s = t = 0, the flow is the identity."""
    with torch.no_grad():
        for net in list(loss.flow_model.s) + list(loss.flow_model.t):
            net[4].weight.zero_()
            net[4].bias.zero_()


def test_flow_tensor_names_and_shapes_match_the_checkpoint():
    names = {k: tuple(v.shape) for k, v in RLELoss().state_dict().items()}
    assert names["flow_model.loc"] == (3,)
    assert names["flow_model.cov"] == (3, 3)
    assert names["flow_model.mask"] == (9, 3)
    for i in range(9):
        for net in "st":
            assert names[f"flow_model.{net}.{i}.0.weight"] == (64, 3)
            assert names[f"flow_model.{net}.{i}.2.weight"] == (64, 64)
            assert names[f"flow_model.{net}.{i}.4.weight"] == (3, 64)
    assert len(names) == 3 + 9 * 2 * 6  # 111, as in docs/stage1.md §8.1


def test_rle_with_identity_flow_matches_hand_value():
    loss = RLELoss()
    identity_flow(loss)
    pred = torch.tensor([[1.0, 0.0, 0.5]])
    target = torch.zeros(1, 3)
    logits = torch.zeros(1, 3)  # σ = 0.5 → ē = (2, 0, 1)
    log_phi = -0.5 * 5.0 - 1.5 * math.log(2 * math.pi)  # standard normal at ē
    # Σ_d [log σ − log φ + log 2σ + |ē_d|] = 3·log 0.5 − 3·log φ + 0 + 3
    expected = 3 * math.log(0.5) - 3 * log_phi + 0.0 + 3.0
    assert abs(loss(pred, logits, target).item() - expected) < 1e-5
    # Two identical samples: the batch mean is the same value.
    two = loss(pred.repeat(2, 1), logits.repeat(2, 1), target.repeat(2, 1)).item()
    assert abs(two - expected) < 1e-5


def test_rle_is_smallest_at_the_target():
    loss = RLELoss()
    identity_flow(loss)
    logits = torch.zeros(1, 3)
    at = loss(torch.zeros(1, 3), logits, torch.zeros(1, 3)).item()
    off = loss(torch.full((1, 3), 0.2), logits, torch.zeros(1, 3)).item()
    assert at < off


def test_flow_log_det_is_the_jacobian_determinant():
    torch.manual_seed(0)
    flow = RealNVP()
    with torch.no_grad():
        for p in flow.parameters():
            p.mul_(50.0)  # make the couplings far from the identity
    x = torch.tensor([[0.3, -0.7, 1.1]], dtype=torch.float64)
    flow = flow.double()
    z, log_det = flow.backward_p(x)
    jac = torch.autograd.functional.jacobian(lambda v: flow.backward_p(v.unsqueeze(0))[0][0], x[0])
    assert abs(torch.linalg.slogdet(jac)[1].item() - log_det.item()) < 1e-9
    assert abs(log_det.item()) > 1e-3  # the check is not trivially 0 = 0


def test_gaussian_kl_hand_value():
    # KL(N(1, 2²) ‖ N(0, 1)) = log(1/2) + (4 + 1)/2 − 1/2
    kl = gaussian_kl(torch.tensor([1.0]), torch.tensor([math.log(4.0)]), torch.tensor([0.0]), torch.tensor([0.0]))
    assert abs(kl.item() - (math.log(0.5) + 2.5 - 0.5)) < 1e-6


def normal(mu, logvar):
    return Normal(torch.cat([torch.as_tensor(mu), torch.as_tensor(logvar)], dim=-1))


def test_imm_losses_one_to_one_kl_mse_and_best_of_k():
    # B = 2, T = 2, K = 2, nz = 1.
    fut = torch.tensor([[[1.0, 0.0], [2.0, 0.0]], [[0.0, 1.0], [0.0, 2.0]]])
    mask = torch.tensor([[1.0, 1.0], [1.0, 0.0]])  # the last step of target 1 is padding
    train = torch.tensor([[[1.0, 1.0], [2.0, 0.0]], [[0.0, 1.0], [5.0, 5.0]]])
    infer = torch.stack([
        torch.stack([fut[0] + 1.0, fut[0] + 0.1]),  # best sample: 4 × 0.01
        torch.stack([fut[1] + 0.5, fut[1] + 3.0]),  # best sample: 2 × 0.25 (masked step ignored)
    ])
    q = normal([[3.0], [0.0]], [[0.0], [0.0]])
    p = normal([[[0.0]], [[0.0]]], [[[0.0]], [[0.0]]])  # [B, 1, nz], as the decoder's prior
    out = imm_losses(fut, mask, train, infer, q, p)
    assert abs(out["mse_loss"].item() - 1.0 / 2) < 1e-6  # one unit error over B = 2
    # One-to-one: (KL(q0‖p0) + KL(q1‖p1)) / 2 = (4.5 + 0) / 2 = 2.25 (above the clip).
    assert abs(out["kld_loss"].item() - 2.25) < 1e-6
    assert abs(out["sample_loss"].item() - (0.04 + 0.5) / 2) < 1e-6
    # All pairs would give (4.5 + 4.5 + 0 + 0) / 2 = 4.5: the pairing matters.
    all_pairs = (q.kl(p).sum() / 2).item()
    assert abs(all_pairs - 4.5) < 1e-6


def test_kld_is_clipped_below_at_two():
    fut = torch.zeros(1, 1, 2)
    q = normal([[0.5]], [[0.0]])
    p = normal([[[0.0]]], [[[0.0]]])
    out = imm_losses(fut, torch.ones(1, 1), fut, fut.unsqueeze(1), q, p)
    assert out["kld_loss"].item() == 2.0


def test_total_is_regression_plus_weighted_imm():
    losses = {k: torch.tensor(v) for k, v in
              {"regression_loss": 1.0, "mse_loss": 2.0, "kld_loss": 3.0, "sample_loss": 4.0}.items()}
    assert total_loss(losses).item() == 10.0
    assert total_loss(losses, 0.5).item() == 5.5


def test_masked_distance_is_the_summed_euclidean_error():
    fut = torch.zeros(2, 3, 2)
    motion = torch.tensor([[[3.0, 4.0], [0.0, 0.0], [1.0, 0.0]], [[0.0, 2.0], [6.0, 8.0], [0.0, 0.0]]])
    mask = torch.tensor([[1.0, 1.0, 0.0], [1.0, 1.0, 1.0]])
    # (5 + 0) + (2 + 10 + 0), over a batch of 2; the masked step counts nothing.
    assert math.isclose(float(masked_distance(fut, mask, motion)), 8.5, rel_tol=1e-5)
    weights = torch.tensor([1.0, 3.0, 1.0])
    assert math.isclose(float(masked_distance(fut, mask, motion, weights)), 18.5, rel_tol=1e-5)
    motion.requires_grad_(True)
    masked_distance(fut, mask, motion).backward()
    assert torch.isfinite(motion.grad).all()  # finite at a zero error too


def test_masked_distance_rounds_the_kink_by_delta():
    fut = torch.zeros(1, 2, 2)
    motion = torch.tensor([[[3.0, 4.0], [0.0, 0.0]]], requires_grad=True)
    mask = torch.ones(1, 2)
    loss = masked_distance(fut, mask, motion, delta=1.0)
    assert math.isclose(float(loss), math.sqrt(26.0) - 1.0, rel_tol=1e-6)  # the zero step adds 0
    loss.backward()
    assert torch.all(motion.grad[0, 1] == 0)  # smooth at 0: no pull from a window already right
