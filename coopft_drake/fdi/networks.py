"""The paper's neural FDI networks (§4.2, eq 10–12): per-arm MLPs and the RBFN classifier.

Training uses torch (MLP: full-batch L-BFGS, :func:`train_mlp`) and numpy (Kohonen SOM, least squares);
inference is plain numpy on preallocated buffers, so the per-tick path allocates nothing and needs no torch.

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


class _FullBatchMse:
    """Loss and gradient of a one-hidden-layer tanh MLP on the full training batch, by hand, for torch.optim.LBFGS.

    The parameters (W1, b1, W2, b2) are float32 tensors; calling the object writes the gradient of
    mean((MLP(X) - Y)^2) + weight_decay / 2 * ||params||^2 into their ``.grad`` and returns that loss.
    Every large intermediate lives in a buffer allocated once: a fresh (N, h) temporary per call costs
    more (page faults) than the arithmetic. tanh(a) is computed as 2 sigmoid(2a) - 1 (the same function
    to float32 rounding; torch's CPU tanh is ~10x slower than its sigmoid)."""

    def __init__(self, params, X, Y, weight_decay: float):
        import torch

        self.params, self.X, self.Y, self.weight_decay = params, X, Y, weight_decay
        n, hidden = len(X), params[0].shape[0]
        self._z = torch.empty(n, hidden)
        self._d = torch.empty(n, hidden)
        self._s = torch.empty(n, hidden)
        self._e = torch.empty(n, Y.shape[1])
        for p in params:
            p.grad = torch.zeros_like(p)

    @staticmethod
    def hidden_layer(W1, b1, X, out=None):
        import torch

        Z = torch.addmm(b1, X, W1.T, out=out)
        return torch.sigmoid_(Z.mul_(2.0)).mul_(2.0).sub_(1.0)

    def __call__(self):
        import torch

        with torch.no_grad():
            W1, b1, W2, b2 = self.params
            Z = self.hidden_layer(W1, b1, self.X, out=self._z)
            E = torch.addmm(b2, Z, W2.T, out=self._e).sub_(self.Y)
            n = E.numel()
            loss = torch.dot(E.view(-1), E.view(-1)) / n
            G = E.mul_(2.0 / n)  # d loss / d output
            D = torch.mm(G, W2, out=self._d)
            D.addcmul_(D, torch.mul(Z, Z, out=self._s), value=-1.0)  # d loss / d (W1 x + b1) = (G W2) (1 - Z^2)
            torch.mm(D.T, self.X, out=W1.grad)
            torch.sum(D, 0, out=b1.grad)
            torch.mm(G.T, Z, out=W2.grad)
            torch.sum(G, 0, out=b2.grad)
            penalty = 0.0
            for p in self.params:
                p.grad.add_(p, alpha=self.weight_decay)
                penalty = penalty + torch.dot(p.view(-1), p.view(-1))
            return loss + 0.5 * self.weight_decay * penalty

    def mse(self, X, Y) -> float:
        """Mean squared error of the current parameters on (X, Y), the penalty left out."""
        import torch

        with torch.no_grad():
            W1, b1, W2, b2 = self.params
            return float(torch.mean((torch.addmm(b2, self.hidden_layer(W1, b1, X), W2.T) - Y) ** 2))


def _lbfgs_fit(loss: _FullBatchMse, X_val, Y_val, epochs: int, history: int, check_every: int) -> tuple:
    """(validation MSE, [W1, b1, W2, b2] as float64 arrays, epochs done) of the best validation check of an
    L-BFGS minimisation of ``loss`` from its parameters' current values (see :func:`train_mlp`)."""
    import torch

    params = loss.params
    opt = torch.optim.LBFGS(
        params, lr=1.0, history_size=history, tolerance_grad=0.0, tolerance_change=0.0, line_search_fn="strong_wolfe"
    )
    best = (np.inf, None, 0)
    done = 0
    while done < epochs:
        chunk = min(check_every, epochs - done)
        opt.param_groups[0].update(max_iter=chunk, max_eval=chunk * 5 // 4 + 1)
        opt.step(loss)
        if opt.state[params[0]].get("n_iter", 0) == done:
            break  # no iteration made progress: a zero gradient
        done = opt.state[params[0]]["n_iter"]
        v = loss.mse(X_val, Y_val)
        if v < best[0]:
            best = (v, [p.numpy().astype(np.float64) for p in params], done)
    if best[1] is None:  # no check (epochs < 1 or a zero gradient at once) or none finite: the current weights
        best = (loss.mse(X_val, Y_val), [p.numpy().astype(np.float64) for p in params], done)
    return best


def train_mlp(
    X: np.ndarray,
    Y: np.ndarray,
    hidden: int = 37,
    *,
    seed: int = 0,
    epochs: int = 2000,
    weight_decay: float = 1e-5,
    validation_fraction: float = 0.15,
    history: int = 100,
    check_every: int = 20,
) -> tuple:
    """Trains one arm's MLP (eq 10-11) on the full batch with L-BFGS; returns (weights, metrics).

    The loss is the mean squared error of the normalised outputs plus ``weight_decay`` / 2 times the
    squared norm of all parameters, minimised in float32 by torch.optim.LBFGS (strong-Wolfe line search,
    ``history`` correction pairs) from a uniform +-1/sqrt(fan_in) start drawn from ``seed`` (which also
    draws the validation split). An epoch is one L-BFGS iteration: a quasi-Newton step whose line search
    evaluates loss and gradient on the whole training set about 1.1 times on average (on the default
    recipe's data, 2000 iterations reach a lower validation loss than 8000 full-batch Adam steps did, in
    about a sixth of the time).

    Early stopping: the validation loss is checked every ``check_every`` epochs and after the last, and
    the weights of the check with the lowest one are kept; ``metrics["best_epoch"]`` is the number of
    epochs done at that check. Training ends early if an iteration cannot make progress (zero gradient).

    The fit runs on one torch thread (the process's setting is restored after): a network this small
    gains nothing from a second one, and with the other core busy the threads' hand-offs made it ~10x
    slower."""
    import torch

    check_training_data("MLP", X, Y)
    X, Y = np.asarray(X, dtype=np.float64), np.asarray(Y, dtype=np.float64)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(X))
    n_val = max(1, int(validation_fraction * len(X)))
    val, tr = order[:n_val], order[n_val:]
    x_mean, x_std = X[tr].mean(0), X[tr].std(0) + 1e-9
    y_mean, y_std = Y[tr].mean(0), Y[tr].std(0) + 1e-9
    Xn, Yn = (X - x_mean) / x_std, (Y - y_mean) / y_std
    X_tr, Y_tr, X_val, Y_val = (torch.tensor(a, dtype=torch.float32) for a in (Xn[tr], Yn[tr], Xn[val], Yn[val]))
    shapes = ((hidden, X.shape[1]), (hidden,), (Y.shape[1], hidden), (Y.shape[1],))
    fan_in = (X.shape[1], X.shape[1], hidden, hidden)
    params = [
        torch.tensor(rng.uniform(-1.0, 1.0, shape) / np.sqrt(f), dtype=torch.float32)
        for shape, f in zip(shapes, fan_in, strict=True)
    ]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        best = _lbfgs_fit(_FullBatchMse(params, X_tr, Y_tr, weight_decay), X_val, Y_val, epochs, history, check_every)
    finally:
        torch.set_num_threads(threads)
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


def squared_distances(U: np.ndarray, C: np.ndarray, rows: int = 256) -> np.ndarray:
    """(N, K) squared Euclidean distances of the rows of U (N, d) to those of C (K, d).

    The same numbers, bit for bit, as ``((U[:, None, :] - C[None, :, :]) ** 2).sum(-1)``, evaluated ``rows``
    rows at a time: the (N, K, d) temporary of the one-shot broadcast (330 MB for the default RBFN's
    patterns and 225 centres) is allocated and page-faulted anew on every call, which made the SOM's
    epochs up to 3x slower."""
    out = np.empty((len(U), len(C)), dtype=np.result_type(U, C))
    for i in range(0, len(U), rows):
        np.sum((U[i : i + rows, None, :] - C[None, :, :]) ** 2, axis=-1, out=out[i : i + rows])
    return out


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
        Phi = np.exp(-squared_distances(U, self.centres) / (2.0 * self.widths**2))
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
        bmu = np.argmin(squared_distances(U, W), axis=1)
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
    Phi = np.exp(-squared_distances(U, C) / (2.0 * widths**2))
    A = np.hstack([Phi, np.ones((len(U), 1))])
    T = np.zeros((len(U), num_classes))
    T[np.arange(len(U)), labels] = 1.0
    W = np.linalg.solve(A.T @ A + ridge * np.eye(A.shape[1]), A.T @ T)
    w = RbfnWeights(C, widths, W, np.asarray(r_std, dtype=float), float(zeta_scale))
    acc = float(np.mean(np.argmax(A @ W, axis=1) == labels))
    return w, {"patterns": int(len(U)), "centres": int(len(C)), "per_sample_accuracy": acc}
