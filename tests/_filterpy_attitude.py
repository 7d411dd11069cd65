"""FilterPy oracle of the attitude filter: the paper's model and the time-stamped cv model
written out with ``filterpy.kalman.KalmanFilter`` (predict + update per row), on the
defaults :func:`steadyaim.estimation.kalman.filter_angles` documents (Table 1: Q = 1e-4,
R = 0.09, P0 = 1 deg²; cv: q = 1e3 deg²/s³, R = P0 = 0.09 deg², P0 rate 30² (deg/s)²,
the first interval the median one). FilterPy does not wrap innovations: the yaw goes in
unwrapped and the estimates are wrapped after."""

from __future__ import annotations

import numpy as np

D2 = np.deg2rad(1.0) ** 2


def filterpy_attitude(att, model: str, t=None) -> np.ndarray:
    """(N, 3) filtered (yaw, pitch, roll), rad, wrapped into (-π, π]; ``att`` (N, 3) finite."""
    from filterpy.kalman import KalmanFilter

    z = np.array(att, dtype=float)
    z[:, 0] = np.unwrap(z[:, 0])
    n = z.shape[0]
    out = np.empty((n, 3))
    if model == "paper":
        kf = KalmanFilter(dim_x=3, dim_z=3)
        kf.F, kf.H = np.eye(3), np.eye(3)
        kf.Q, kf.R, kf.P = 1e-4 * D2 * np.eye(3), 0.09 * D2 * np.eye(3), 1.0 * D2 * np.eye(3)
        kf.x = z[0].copy()
        for i in range(n):
            kf.predict()
            kf.update(z[i])
            out[i] = kf.x
    elif model == "cv":
        q, r = 1e3 * D2, 0.09 * D2
        kf = KalmanFilter(dim_x=6, dim_z=3)
        kf.H = np.zeros((3, 6))
        kf.H[[0, 1, 2], [0, 2, 4]] = 1.0
        kf.R = r * np.eye(3)
        kf.P = np.diag(np.tile([r, 900.0 * D2], 3))
        kf.x = np.zeros(6)
        kf.x[0::2] = z[0]
        d = np.diff(t)
        dt0 = float(np.median(d[d > 0]))
        for i in range(n):
            dt = dt0 if i == 0 else float(t[i] - t[i - 1])
            F = np.kron(np.eye(3), [[1.0, dt], [0.0, 1.0]])
            Q = np.kron(np.eye(3), q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]]))
            kf.predict(F=F, Q=Q)
            kf.update(z[i])
            out[i] = kf.x[0::2]
    else:
        raise ValueError(model)
    return np.angle(np.exp(1j * out))
