"""The paper's neural FDI networks (§4.2, eq 10–12): per-arm MLPs and the RBFN classifier.

Training uses torch (MLP) and numpy (Kohonen SOM, least squares); inference is plain numpy on
preallocated buffers, so the per-tick path allocates nothing and needs no torch.

- MLP i maps [q_i, q̇_i, h_i, tau_i] at tick k (12 inputs) to q̇_i at tick k + 1 (3 outputs), eq 10–11;
  the residual is r_i = measured - predicted (eq 12). Inputs and outputs are normalised with the
  training set's mean and std, stored with the weights.
- The RBFN takes [r / r_std (3m), zeta (3m)] and gives 6m + 1 outputs (FSJF per joint, LJF per joint,
  normal). Its centres are the prototypes of a Kohonen self-organising map (a 2-D grid trained with a
  shrinking Gaussian neighbourhood and a decaying learning rate, batch form), the widths the mean
  distance of each centre to its two nearest centres, and the output weights a ridge least-squares
  fit to one-hot class targets.
"""

from dataclasses import dataclass

import numpy as np

MLP_INPUTS = 12
MLP_OUTPUTS = 3


class TrainingDataError(ValueError):
    """The data set cannot be trained on (empty, or non-finite values)."""


def check_training_data(name: str, *arrays) -> None:
    for a in arrays:
        a = np.asarray(a)
        if a.size == 0 or a.shape[0] == 0:
            raise TrainingDataError(f"{name}: the training set is empty")
        if not np.all(np.isfinite(a)):
            bad = int(np.sum(~np.isfinite(a)))
            raise TrainingDataError(f"{name}: the training set contains {bad} non-finite values (NaN or inf)")


@dataclass
class MlpWeights:
    """One arm's MLP: y = W2 tanh(W1 (x - x_mean) / x_std + b1) + b2, then * y_std + y_mean."""

    W1: np.ndarray
    b1: np.ndarray
    W2: np.ndarray
    b2: np.ndarray
    x_mean: np.ndarray
    x_std: np.ndarray
    y_mean: np.ndarray
    y_std: np.ndarray

    @property
    def hidden(self) -> int:
        return self.W1.shape[0]

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Batch prediction (N, 12) -> (N, 3)."""
        Z = np.tanh(((X - self.x_mean) / self.x_std) @ self.W1.T + self.b1)
        return (Z @ self.W2.T + self.b2) * self.y_std + self.y_mean


class MlpInference:
    """Allocation-free single-sample MLP evaluation (scratch buffers only, no state)."""

    def __init__(self, w: MlpWeights):
        self._w = w
        self._x = np.zeros(MLP_INPUTS)
        self._z = np.zeros(w.hidden)
        self._y = np.zeros(MLP_OUTPUTS)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        w = self._w
        np.subtract(x, w.x_mean, out=self._x)
        np.divide(self._x, w.x_std, out=self._x)
        np.dot(w.W1, self._x, out=self._z)
        np.add(self._z, w.b1, out=self._z)
        np.tanh(self._z, out=self._z)
        np.dot(w.W2, self._z, out=self._y)
        np.add(self._y, w.b2, out=self._y)
        np.multiply(self._y, w.y_std, out=self._y)
        np.add(self._y, w.y_mean, out=self._y)
        return self._y


def train_mlp(
    X: np.ndarray,
    Y: np.ndarray,
    hidden: int = 37,
    *,
    seed: int = 0,
    epochs: int = 3000,
    lr: float = 3e-3,
    weight_decay: float = 1e-5,
    validation_fraction: float = 0.15,
) -> tuple:
    """Trains one arm's MLP (eq 10-11) with Adam on the full batch; returns (weights, metrics).

    The weights of the epoch with the lowest validation loss are kept (early stopping)."""
    import torch

    check_training_data("MLP", X, Y)
    X, Y = np.asarray(X, dtype=np.float64), np.asarray(Y, dtype=np.float64)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(X))
    n_val = max(1, int(validation_fraction * len(X)))
    val, tr = order[:n_val], order[n_val:]
    x_mean, x_std = X[tr].mean(0), X[tr].std(0) + 1e-9
    y_mean, y_std = Y[tr].mean(0), Y[tr].std(0) + 1e-9
    torch.manual_seed(seed)
    Xt = torch.tensor((X - x_mean) / x_std, dtype=torch.float32)
    Yt = torch.tensor((Y - y_mean) / y_std, dtype=torch.float32)
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, Y.shape[1]))
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    tr_t, val_t = torch.tensor(tr), torch.tensor(val)
    X_tr, Y_tr, X_val, Y_val = Xt[tr_t], Yt[tr_t], Xt[val_t], Yt[val_t]  # gathered once, not per epoch
    best = (np.inf, None, 0)
    for epoch in range(epochs):
        opt.zero_grad()
        loss = torch.mean((net(X_tr) - Y_tr) ** 2)
        loss.backward()
        opt.step()
        if epoch % 20 == 0 or epoch == epochs - 1:
            with torch.no_grad():
                v = float(torch.mean((net(X_val) - Y_val) ** 2))
            if v < best[0]:
                best = (v, [p.detach().numpy().astype(np.float64).copy() for p in net.parameters()], epoch)
    W1, b1, W2, b2 = best[1]
    w = MlpWeights(W1, b1, W2, b2, x_mean, x_std, y_mean, y_std)
    resid = Y - w.predict(X)
    metrics = {
        "patterns": int(len(X)),
        "hidden": hidden,
        "best_epoch": best[2],
        "validation_mse_normalised": best[0],
        "residual_std": resid[val].std(0).tolist(),
    }
    return w, metrics


ZETA_SCALE = 10.0
"""Weight of the zeta indicators in the RBFN input, in residual standard deviations. The residual of a
faulty joint reaches 10-30 std within a few samples; with zeta in {0, 1} unscaled, the distances would
all but ignore it, and zeta is what tells a locked joint (at rest) from a free-swinging one."""


@dataclass
class RbfnWeights:
    """RBFN: phi_c = exp(-||u - c||^2 / (2 s_c^2)); outputs = [phi, 1] @ W; u = [r / r_std, s zeta]."""

    centres: np.ndarray
    widths: np.ndarray
    W: np.ndarray
    r_std: np.ndarray
    zeta_scale: float = ZETA_SCALE

    def outputs(self, R: np.ndarray, Z: np.ndarray) -> np.ndarray:
        """Batch outputs (N, classes) for residuals R (N, 3m) and indicators Z (N, 3m)."""
        U = np.hstack([R / self.r_std, self.zeta_scale * Z])
        d2 = ((U[:, None, :] - self.centres[None, :, :]) ** 2).sum(-1)
        Phi = np.exp(-d2 / (2.0 * self.widths**2))
        return np.hstack([Phi, np.ones((len(U), 1))]) @ self.W


def kohonen_som(
    U: np.ndarray, grid=(10, 10), *, epochs: int = 40, seed: int = 0, sigma0: float | None = None, sigma_end: float = 0.5
) -> np.ndarray:
    """Batch Kohonen self-organising map on a 2-D grid; returns the prototypes (grid[0]*grid[1], dim).

    Schedule: the neighbourhood width shrinks exponentially from ``sigma0`` (half the larger grid side)
    to ``sigma_end`` grid units over the epochs; each epoch every prototype moves to the
    neighbourhood-weighted mean of the samples (the batch form of Kohonen's rule, i.e. a learning rate
    that decays as 1 / (accumulated neighbourhood weight))."""
    rng = np.random.default_rng(seed)
    rows, cols = grid
    k = rows * cols
    coords = np.array([(i, j) for i in range(rows) for j in range(cols)], dtype=float)
    W = U[rng.choice(len(U), size=k, replace=len(U) < k)].copy()
    sigma0 = max(rows, cols) / 2.0 if sigma0 is None else sigma0
    grid_d2 = ((coords[:, None, :] - coords[None, :, :]) ** 2).sum(-1)
    for e in range(epochs):
        sigma = sigma0 * (sigma_end / sigma0) ** (e / max(epochs - 1, 1))
        bmu = np.argmin(((U[:, None, :] - W[None, :, :]) ** 2).sum(-1), axis=1)
        H = np.exp(-grid_d2 / (2.0 * sigma**2))  # (k, k) neighbourhood between prototypes
        weights = H[:, bmu]  # (k, N)
        W = (weights @ U) / (weights.sum(axis=1, keepdims=True) + 1e-12)
    return W


def train_rbfn(
    R: np.ndarray,
    Z: np.ndarray,
    labels: np.ndarray,
    num_classes: int,
    r_std: np.ndarray,
    *,
    grid=(15, 15),
    seed: int = 0,
    ridge: float = 1e-3,
    zeta_scale: float = ZETA_SCALE,
) -> tuple:
    """Trains the RBFN on residuals R (N, 3m), indicators Z (N, 3m) and integer labels (N,)."""
    check_training_data("RBFN", R, Z, labels)
    U = np.hstack([R / r_std, zeta_scale * Z])
    C = kohonen_som(U, grid, seed=seed)
    d = np.sqrt(((C[:, None, :] - C[None, :, :]) ** 2).sum(-1))
    np.fill_diagonal(d, np.inf)
    widths = np.sort(d, axis=1)[:, :2].mean(axis=1)
    widths = np.maximum(widths, 1e-3)
    Phi = np.exp(-((U[:, None, :] - C[None, :, :]) ** 2).sum(-1) / (2.0 * widths**2))
    A = np.hstack([Phi, np.ones((len(U), 1))])
    T = np.zeros((len(U), num_classes))
    T[np.arange(len(U)), labels] = 1.0
    W = np.linalg.solve(A.T @ A + ridge * np.eye(A.shape[1]), A.T @ T)
    w = RbfnWeights(C, widths, W, np.asarray(r_std, dtype=float), float(zeta_scale))
    acc = float(np.mean(np.argmax(A @ W, axis=1) == labels))
    return w, {"patterns": int(len(U)), "centres": int(len(C)), "per_sample_accuracy": acc}
