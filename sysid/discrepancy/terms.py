"""The library of state and input terms acting as extra accelerations, and the sparse regression (STLSQ with
t-statistic thresholding) of a residual over it, as equations."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sitl import layout as L
from sysid.discrepancy.data import FRAME_S
from sysid.discrepancy.kernels import N_RIGID, propagate_sensitivity
from sysid.discrepancy.options import FORCING
from sysid.discrepancy.replay import Prepared, ReplayResult, active_channels, linearize_all
from sysid.discrepancy.results import SparseFit

__all__ = ["SparseRegression", "inertial_to_body", "library_features", "library_sensitivities", "measured_columns",
           "sparse_regression"]


def library_features(prep: Prepared, lin: dict, idx) -> tuple[np.ndarray, list]:
    """Features per frame of each horizon: (h, n-1, m) and their names with units."""
    opt = prep.options
    sticks = prep.data.sticks
    cg_h = prep.params["ground.cg_height_landed_m"]
    names = [("1", "")]
    feats = []
    for j, hi in enumerate(idx):
        k0 = prep.K0[hi]
        X = lin["X"][j][:-1]
        phi, th, psi = X[:, L.X_EUL], X[:, L.X_EUL + 1], X[:, L.X_EUL + 2]
        vI = X[:, L.X_VEL:L.X_VEL + 3]
        vB = inertial_to_body(phi, th, psi, vI)
        ks = np.arange(k0, k0 + prep.n - 1)
        s = sticks[ks]
        sd = (sticks[ks] - sticks[np.maximum(ks - 1, 0)]) / FRAME_S
        sdel = sticks[np.maximum(ks - opt.delay_frames, 0)]
        height = -X[:, L.X_POS + 2] - cg_h
        cols = [np.ones(ks.size), vB[:, 0], vB[:, 1], vB[:, 2], X[:, L.X_OMG], X[:, L.X_OMG + 1], X[:, L.X_OMG + 2],
                phi, th, height, vB[:, 0] * np.abs(vB[:, 0]), vB[:, 1] * np.abs(vB[:, 1]),
                *[s[:, j] for j in range(4)], *[sd[:, j] for j in range(4)], *[sdel[:, j] for j in range(4)]]
        feats.append(np.column_stack(cols))
    if not names[1:]:
        names = [("1", ""), ("u_B", "m/s"), ("v_B", "m/s"), ("w_B", "m/s"), ("p", "rad/s"), ("q", "rad/s"),
                 ("r", "rad/s"), ("phi", "rad"), ("theta", "rad"), ("height", "m"), ("u_B|u_B|", "m^2/s^2"),
                 ("v_B|v_B|", "m^2/s^2"),
                 *[(f"stick_{a}", "") for a in ("roll", "pitch", "collective", "yaw")],
                 *[(f"d/dt stick_{a}", "1/s") for a in ("roll", "pitch", "collective", "yaw")],
                 *[(f"stick_{a}(t-{opt.delay_frames * FRAME_S:.2f} s)", "") for a in
                   ("roll", "pitch", "collective", "yaw")]]
    return np.stack(feats), names


def inertial_to_body(phi, th, psi, vI):
    cph, sph, cth, sth, cps, sps = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th), np.cos(psi), np.sin(psi)
    # R_IB columns: body axes in I (ZYX Euler); v_B = R_IB^T v_I
    r00, r10, r20 = cth * cps, cth * sps, -sth
    r01, r11, r21 = sph * sth * cps - cph * sps, sph * sth * sps + cph * cps, sph * cth
    r02, r12, r22 = cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth
    vx, vy, vz = vI[:, 0], vI[:, 1], vI[:, 2]
    return np.column_stack([r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz,
                            r02 * vx + r12 * vy + r22 * vz])


def library_sensitivities(prep: Prepared, lin: dict, idx):
    """Output sensitivities to each library term acting on each forcing channel.

    Returns S (h, n, 6, 6 m), the column names [(forcing, feature)], and the
    feature scales (RMS over the horizons) used to normalise the regression.
    """
    feats, fnames = library_features(prep, lin, idx)
    h, nm1, m = feats.shape
    scale = np.sqrt(np.mean(feats ** 2, axis=(0, 1)))
    scale[scale == 0] = 1.0
    S = np.zeros((h, prep.n, 6, 6 * m))
    for j in range(len(idx)):
        F = np.zeros((nm1, 6, 6 * m))
        for c in range(6):
            F[:, c, c * m:(c + 1) * m] = feats[j] / scale[None, :]
        _, S[j] = propagate_sensitivity(lin["Phi"][j], lin["Gam"][j], F)
    cols = [(FORCING[c], fnames[f]) for c in range(6) for f in range(m)]
    return S, cols, np.tile(scale, 6)


def _project_out(prep, lin, idx, S, resid):
    """Weighted residual and columns with the horizon initial-state directions projected out."""
    w = 1.0 / prep.sigma
    rs, Ss = [], []
    for j in range(len(idx)):
        Jx = (lin["Sx"][j] * w[None, :, None]).reshape(-1, N_RIGID)
        Q, _ = np.linalg.qr(Jx)
        r = (resid[j] * w[None, :]).reshape(-1)
        A = (S[j] * w[None, :, None]).reshape(-1, S.shape[-1])
        rs.append(r - Q @ (Q.T @ r))
        Ss.append(A - Q @ (Q.T @ A))
    return np.concatenate(rs), np.vstack(Ss)


@dataclass
class SparseRegression:
    """STLSQ of the residual acceleration over the library, thresholded on t-statistics.

    ``fit(A, r)`` returns self; ``coef_`` (physical units), ``t_`` and ``terms()``
    give the kept terms.
    """

    t_threshold: float = 6.0
    max_iter: int = 10
    ridge: float = 1e-8
    columns: list = field(default_factory=list)
    scales: np.ndarray | None = None

    max_terms: int = 6

    def _ls(self, A, r, keep):
        Ak = A[:, keep]
        G = Ak.T @ Ak
        G = G + self.ridge * np.trace(G) / max(G.shape[0], 1) * np.eye(G.shape[0])
        ck = np.linalg.solve(G, Ak.T @ r)
        res = r - Ak @ ck
        dof = max(A.shape[0] - int(keep.sum()), 1)
        s2 = float(res @ res) / dof
        se = np.sqrt(np.maximum(np.diag(np.linalg.inv(G)) * s2, 1e-300))
        return ck, ck / se

    def fit(self, A, r):
        """Forward selection of the best-correlated term, then sequential thresholding of |t|."""
        m = A.shape[1]
        keep = np.zeros(m, bool)
        norms = np.sqrt(np.sum(A * A, axis=0))
        norms[norms == 0] = np.inf
        res = r.copy()
        for _ in range(self.max_terms):
            score = np.abs(A.T @ res) / norms
            score[keep] = 0.0
            j = int(np.argmax(score))
            trial = keep.copy()
            trial[j] = True
            ck, tk = self._ls(A, r, trial)
            if abs(tk[np.flatnonzero(trial) == j][0]) < self.t_threshold:
                break
            keep = trial
            res = r - A[:, keep] @ ck
        for _ in range(self.max_iter):   # STLSQ: drop terms whose |t| fell below the threshold
            if not keep.any():
                break
            ck, tk = self._ls(A, r, keep)
            small = np.abs(tk) < self.t_threshold
            if not small.any():
                break
            idx = np.flatnonzero(keep)
            keep[idx[small]] = False
        coef = np.zeros(m)
        tval = np.zeros(m)
        if keep.any():
            ck, tk = self._ls(A, r, keep)
            coef[keep] = ck
            tval[keep] = tk
        self.keep_ = keep
        self.coef_norm_ = coef
        self.t_ = tval
        sc = self.scales if self.scales is not None else np.ones(m)
        self.coef_ = coef / sc
        return self

    def predict(self, A):
        return A @ self.coef_norm_

    def terms(self) -> list:
        out = []
        for j in np.flatnonzero(self.keep_):
            (ch, acc, unit), (fname, funit) = self.columns[j]
            out.append({"channel": ch, "acceleration": acc, "variable": fname, "coefficient": float(self.coef_[j]),
                        "units": f"{unit} per {funit}" if funit else unit, "t": float(self.t_[j])})
        out.sort(key=lambda d: -abs(d["t"]))
        return out

    def equations(self) -> list[str]:
        """One line per forcing channel: ``pitch: q_dot += -0.512 * u_B (...)``."""
        by = {}
        for d in self.terms():
            by.setdefault((d["channel"], d["acceleration"]), []).append(d)
        lines = []
        for (ch, acc), ds in by.items():
            rhs = " + ".join(f"{d['coefficient']:.4g}" + ("" if d["variable"] == "1" else f" * {d['variable']}")
                             for d in ds)
            lines.append(f"{ch}: {acc} += {rhs}")
        return lines


def _lin(prep, rep, idx):
    """Per-frame matrices, sensitivities and states along the replay of horizons ``idx``."""
    Phi, Gam, Sx, X = linearize_all(prep, rep.kp, rep.X0[idx], idx, with_gam=True)
    return {"Phi": Phi, "Gam": Gam, "Sx": Sx, "X": X}


def measured_columns(prep: Prepared, cols) -> np.ndarray:
    """Indices of the library columns whose forcing channel the log measures (:func:`active_channels`)."""
    act = set(active_channels(prep))
    return np.array([j for j, ((ch, _, _), _) in enumerate(cols) if ch in act], int)


def sparse_regression(prep: Prepared, rep: ReplayResult) -> SparseFit:
    """Sparse regression of the residual over the library; trained and validated on the split."""
    opt = prep.options
    ok = rep.ok
    tr = np.flatnonzero(prep.train & ok)[:opt.max_library_horizons]
    te = np.flatnonzero(~prep.train & ok)[:opt.max_library_horizons]
    resid = rep.residual(prep)
    lin_tr = _lin(prep, rep, tr)
    lin_te = _lin(prep, rep, te)
    S_tr, cols, scales = library_sensitivities(prep, lin_tr, tr)
    # terms only on the channels the log measures (an attitude-only log: no x, y or height acceleration)
    keep = measured_columns(prep, cols)
    cols, scales = [cols[j] for j in keep], scales[keep]
    r_tr, A_tr = _project_out(prep, lin_tr, tr, S_tr[..., keep], resid[tr])
    model = SparseRegression(opt.stlsq_t, columns=cols, scales=scales).fit(A_tr, r_tr)
    S_te, _, _ = library_sensitivities(prep, lin_te, te)
    r_te, A_te = _project_out(prep, lin_te, te, S_te[..., keep], resid[te])
    pred = model.predict(A_te)
    gain = float(r_te @ r_te - (r_te - pred) @ (r_te - pred))
    # correlation of the residual with each column (held-out), for localisation
    norms = np.sqrt(np.sum(A_te ** 2, axis=0)) * max(np.sqrt(r_te @ r_te), 1e-300)
    corr = (A_te.T @ r_te) / np.maximum(norms, 1e-300)
    order = np.argsort(-np.abs(corr))[:10]
    top = [{"channel": cols[j][0][0], "acceleration": cols[j][0][1], "variable": cols[j][1][0],
            "correlation": float(corr[j])} for j in order]
    return SparseFit(model.terms(), model.equations(), gain / max(float(r_te @ r_te), 1e-300), top)
