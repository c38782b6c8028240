"""coopft_drake.fdi.networks: the full-batch L-BFGS fit of one arm's MLP (train_mlp: its error, determinism,
early stopping and hand-written gradient) and the RBFN's blocked squared distances."""

import numpy as np
import pytest
import torch

from coopft_drake.fdi import networks as NN


def _smooth(n=2000, seed=1):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 12))
    Y = np.stack([np.sin(X[:, 0]) + 0.5 * X[:, 3], X[:, 1] * X[:, 2] * 0.3, np.tanh(X[:, 6] - X[:, 9])], axis=1)
    return X, Y


def _validation_mse(w, X, Y, seed, fraction=0.15):
    """The normalised validation MSE of weights w, on the split train_mlp draws from ``seed``."""
    val = np.random.default_rng(seed).permutation(len(X))[: max(1, int(fraction * len(X)))]
    return float(np.mean(((Y[val] - w.predict(X[val])) / w.y_std) ** 2))


def test_mlp_fits_a_smooth_map_to_a_stated_error():
    X, Y = _smooth()
    w, m = NN.train_mlp(X, Y, 16, seed=0, epochs=300)
    assert m["patterns"] == 2000 and m["hidden"] == 16 and w.hidden == 16
    assert m["validation_mse_normalised"] < 5e-4  # 2.4e-4 when written: > 99.9 % of the variance explained
    assert np.all(np.array(m["residual_std"]) < 0.04 * Y.std(0))
    assert 0 < m["best_epoch"] <= 300
    assert m["validation_mse_normalised"] == pytest.approx(_validation_mse(w, X, Y, seed=0), rel=1e-4)


def test_mlp_fit_is_deterministic_per_seed():
    X, Y = _smooth(600)
    (w1, m1), (w2, m2), (w3, m3) = (NN.train_mlp(X, Y, 8, seed=s, epochs=60) for s in (3, 3, 4))
    for name in ("W1", "b1", "W2", "b2", "x_mean", "x_std", "y_mean", "y_std"):
        np.testing.assert_array_equal(getattr(w1, name), getattr(w2, name))
    assert m1 == m2
    assert not np.array_equal(w1.W1, w3.W1) and m1["validation_mse_normalised"] != m3["validation_mse_normalised"]


def test_early_stopping_keeps_the_best_checked_weights():
    """On noisy data a 37-unit network overfits 170 training samples: the validation loss is lowest at the
    first check, and a longer fit returns exactly those weights (the fit is the same up to there)."""
    rng = np.random.default_rng(4)
    X = rng.normal(size=(200, 12))
    Y = np.sin(X[:, :3]) + 0.5 * rng.normal(size=(200, 3))
    w_short, m_short = NN.train_mlp(X, Y, 37, seed=0, epochs=20)
    w_long, m_long = NN.train_mlp(X, Y, 37, seed=0, epochs=400)
    assert m_short["best_epoch"] == 20 and m_long["best_epoch"] == 20
    np.testing.assert_array_equal(w_long.W1, w_short.W1)
    assert m_long["validation_mse_normalised"] == m_short["validation_mse_normalised"]
    assert m_long["validation_mse_normalised"] == pytest.approx(_validation_mse(w_long, X, Y, seed=0), rel=1e-4)


def test_longer_fits_never_validate_worse():
    X, Y = _smooth(1500)
    vals = [NN.train_mlp(X, Y, 12, seed=2, epochs=e)[1]["validation_mse_normalised"] for e in (40, 120, 240)]
    assert vals[0] >= vals[1] >= vals[2]
    assert vals[2] < 0.5 * vals[0]


def test_hand_written_gradient_matches_autograd():
    rng = np.random.default_rng(5)
    X = torch.tensor(rng.normal(size=(300, 12)), dtype=torch.float32)
    Y = torch.tensor(rng.normal(size=(300, 3)), dtype=torch.float32)
    shapes = ((9, 12), (9,), (3, 9), (3,))
    params = [torch.tensor(rng.normal(scale=0.5, size=s), dtype=torch.float32) for s in shapes]
    loss = NN._FullBatchMse(params, X, Y, weight_decay=1e-2)
    value = float(loss())
    ref = [p.clone().requires_grad_() for p in params]
    W1, b1, W2, b2 = ref
    expected = torch.mean((torch.tanh(X @ W1.T + b1) @ W2.T + b2 - Y) ** 2) + 0.5e-2 * sum((p * p).sum() for p in ref)
    expected.backward()
    assert value == pytest.approx(expected.item(), rel=1e-5)
    for p, r in zip(params, ref, strict=True):
        np.testing.assert_allclose(p.grad.numpy(), r.grad.numpy(), rtol=1e-4, atol=1e-6)
    with torch.no_grad():
        mse = float(torch.mean((torch.tanh(X @ W1.T + b1) @ W2.T + b2 - Y) ** 2))
    assert loss.mse(X, Y) == pytest.approx(mse, rel=1e-5)


@pytest.mark.parametrize("rows", [1, 7, 256, 5000])
def test_squared_distances_are_the_broadcast_bit_for_bit(rows):
    rng = np.random.default_rng(6)
    U, C = rng.normal(size=(1000, 12)), rng.normal(size=(37, 12))
    np.testing.assert_array_equal(NN.squared_distances(U, C, rows), ((U[:, None, :] - C[None, :, :]) ** 2).sum(-1))
    U32, C32 = U.astype(np.float32), C.astype(np.float32)
    d32 = NN.squared_distances(U32, C32, rows)
    assert d32.dtype == np.float32
    np.testing.assert_array_equal(d32, ((U32[:, None, :] - C32[None, :, :]) ** 2).sum(-1))


def test_mlp_fit_runs_on_one_thread_and_restores_the_setting():
    X, Y = _smooth(300)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        NN.train_mlp(X, Y, 4, seed=0, epochs=5)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
