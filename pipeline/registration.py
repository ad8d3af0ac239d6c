"""Point-to-plane ICP between two point clouds, with the registration's information matrix and its
degenerate directions (the LIDAR-aided navigation's measurement, pipeline/lidar_nav.py).

The correction sought is a small rigid motion of the source cloud about its centroid c,

    p' = c + exp([δθ×]) (p - c) + δt,

that puts each source point on the tangent plane of its nearest target point q with normal n:
r = n·(p' - q) (Chen & Medioni, "Object modelling by registration of multiple range images",
IVC 10(3), 1992; linearised as in Low, "Linear least-squares optimization for point-to-plane ICP",
UNC TR04-004, 2004). With the scaled parameter x = [δt, L δθ] (L: the RMS radius of the source
about c, so all six components are metres) each pair gives the Jacobian row
J = [nᵀ, ((p - c) × n)ᵀ / L] and the Gauss-Newton system (Jᵀ W J) x = -Jᵀ W r, W the Huber weights.

Degeneracy (Zhang, Kaess & Singh, "On degeneracy of optimization-based state estimation problems",
ICRA 2016): the eigen-decomposition of H = Jᵀ W J / σ² (σ² the weighted residual variance, at least
`range_sigma_m`²) gives the information per direction; a direction is *observed* when its
eigenvalue is at least `min_eigen_ratio` of the largest one and its standard deviation
1/√λ is at most `max_sigma_m`. Each Gauss-Newton step is solved in the observed subspace only
("solution remapping"), so the correction never moves along a direction the geometry does not
constrain (a flat wall: the two in-plane translations and the rotation about its normal).

The returns' beam-footprint bias (`footprint`, issue 18): a return is the constant-fraction time of the
echo of a 2 mrad footprint, not of the boresight point. On a locally planar surface tilted by α to the
beam the footprint's range spread is σ_b = R tan α θ/4 (θ the full 1/e² divergence: the footprint's
1σ radius is Rθ/4), the echo a Gaussian of σ √(s² + σ_b²) (s the pulse's range σ), and a discriminator at
fraction f times it early by Δr = (√(s² + σ_b²) − s)·√(−2 ln f) (docs/lidar.md, "Beam-filling targets").
The point then lies Δr |n·u| off the surface along its normal (u the beam direction), toward the
sensor. With each point's sensor origin given (source: `source_origins_m`; target: `make_target(...,
origins_m=)`), every pair's residual is corrected by the predicted offsets b = −Δr (n·u) of both its
points (`footprint: correct`; `variance`: the variance only); the incidence is taken from the source's
own PCA normals. The model's own error enters the pair's variance (`footprint_variance_m2`) as
k² (b_p² + b_q²) (`footprint_error_form: independent`, k = `footprint_model_error` = 1: the prediction's
own size, the default) or k² (b_p − b_q)² (`common`: one relative error for both points of a pair, the
same surface at an incidence taken from one normal, so that a pair whose offsets are equal — far out
the frame and its map frames differ by only 13-40 % in range on hdt1b — keeps its weight). Measured
against the simulator's exact boresight points (docs/pipeline.md, "The footprint model's own
uncertainty"), the corrected residual's error is of the size of the individual offsets (median
0.75 √(b_p² + b_q²)) and not of their difference (median 1.8 |b_p − b_q|), so the independent form
stays the default (on 10 hdt1b seeds the forms' mean window errors agree to 2 mm). Only between two
measured clouds: a target without origins (a surveyed model) leaves the registration as it was. On
hdt1b the uncorrected offsets are what biased the registration laterally: the grazing surfaces that
carry the lateral information (the van gaps' side faces, the hemisphere flanks) are all seen from the
track side, and their offset grows with the range (docs/pipeline.md).

Nearest neighbours: scipy's cKDTree; normals: PCA of the k nearest target points. Everything is
vectorised over points; the loop is over the Gauss-Newton iterations only. It ends when a step is below
`convergence_m` or the pair set repeats one of the last `CYCLE_MEMORY` (4) sets: on hdt1b the nearest
neighbours cycle between 2-4 sets (a neighbour that flips as the gate shrinks) with the solution moving
< 1 mm, which ran the earlier "same pairs twice" rule to `max_iterations` and left the frame unfed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from hdtsim.pipeline.config import RegistrationConfig

DIRECTION_NAMES = ("tx", "ty", "tz", "rx", "ry", "rz")
# the correspondences of ICP can cycle between a few pair sets (a nearest neighbour that flips as the
# gate shrinks); a pair set seen within this many iterations ends it as converged
CYCLE_MEMORY = 4


@dataclass(frozen=True)
class Target:
    """A registration target: points, unit normals, their planarity and the search tree."""

    points_m: np.ndarray  # (M, 3)
    normals: np.ndarray  # (M, 3)
    planarity: np.ndarray  # (M,) 1 - λ_min / λ_mid of the neighbourhood (1: flat)
    tree: cKDTree
    # optional (M,) int: which map frame each point comes from (0..n-1); the registration then reports the
    # information each frame contributes (Registration.label_information)
    labels: np.ndarray | None = None
    # optional: each point's beam direction (M, 3, unit, sensor -> point) and range (M,) when it was measured
    # (from the sensor origins given to make_target); without them its footprint bias is taken as zero
    # (a surveyed model's exact surface)
    beam_dirs: np.ndarray | None = None
    ranges_m: np.ndarray | None = None


@dataclass(frozen=True)
class Registration:
    """The correction of the source cloud (about `centre_m`, in the target's frame) and its statistics.

    delta = [δt (m), δθ (rad)]; `information` is the inverse covariance of delta (units 1/m², 1/(m rad),
    1/rad²); `eigenvalues`/`eigenvectors` are those of the scaled information (x = [δt, L δθ], 1/m²),
    ascending; `observed` flags each eigen-direction fed to the estimate."""

    delta: np.ndarray  # (6,)
    centre_m: np.ndarray  # (3,)
    scale_m: float  # L
    information: np.ndarray  # (6, 6) of delta
    eigenvalues: np.ndarray  # (6,) scaled, ascending
    eigenvectors: np.ndarray  # (6, 6) columns, scaled parameters
    observed: np.ndarray  # (6,) bool per eigen-direction
    n_source: int
    n_pairs: int
    rms_m: float
    sigma_m: float
    iterations: int
    converged: bool
    # (n_labels, 6, 6): the scaled information (x = [δt, L δθ]) of the pairs with each labelled target
    # part at the last iteration (they sum to the total); empty without target labels
    label_information: np.ndarray = field(default_factory=lambda: np.zeros((0, 6, 6)))

    @property
    def rotation(self) -> Rotation:
        return Rotation.from_rotvec(self.delta[3:])

    @property
    def n_observed(self) -> int:
        return int(self.observed.sum())

    @property
    def weakest_direction(self) -> np.ndarray:
        """The least-constrained direction (unit, scaled parameters [tx ty tz rx·L ry·L rz·L])."""
        return self.eigenvectors[:, 0]

    def apply(self, points_m: np.ndarray) -> np.ndarray:
        P = np.asarray(points_m, float)
        return self.centre_m + self.rotation.apply(P - self.centre_m) + self.delta[:3]

    def observed_projection(self) -> tuple[np.ndarray, np.ndarray]:
        """(U, S): the observed eigen-directions in delta's parameters (6, k) and their variances (k,),
        so that Uᵀ delta is measured with covariance diag(S)."""
        D = np.diag([1.0, 1.0, 1.0, self.scale_m, self.scale_m, self.scale_m])
        V = self.eigenvectors[:, self.observed]  # scaled: y = Vᵀ x, x = D delta
        lam = self.eigenvalues[self.observed]
        return D @ V, 1.0 / lam


def estimate_normals(points_m: np.ndarray, k: int, tree: cKDTree | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (smallest principal axis of the k nearest neighbours) and planarity per point
    (`tree`: a k-d tree of these points already built)."""
    P = np.asarray(points_m, float)
    k = int(min(k, len(P)))
    tree = cKDTree(P) if tree is None else tree
    _, idx = tree.query(P, k=k)
    nb = P[idx.reshape(len(P), k)]
    d = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", d, d) / k
    w, v = np.linalg.eigh(cov)
    normals = v[:, :, 0]
    planarity = 1.0 - w[:, 0] / np.maximum(w[:, 1], 1e-30)
    return normals, planarity


def _beams(points_m: np.ndarray, origins_m: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(unit beam directions sensor -> point, ranges) of points measured from `origins_m` (None: None)."""
    if origins_m is None:
        return None, None
    d = np.asarray(points_m, float) - np.asarray(origins_m, float)
    r = np.linalg.norm(d, axis=1)
    return d / np.maximum(r, 1e-12)[:, None], r


def make_target(points_m: np.ndarray, cfg: RegistrationConfig, labels: np.ndarray | None = None,
                origins_m: np.ndarray | None = None) -> Target:
    """A target of measured points (their normals and planarity by PCA); `origins_m` (M, 3): the sensor
    origin each point was measured from (its footprint bias is then modelled, module docstring)."""
    P = np.ascontiguousarray(points_m, float)
    tree = cKDTree(P)
    n, planarity = estimate_normals(P, cfg.normal_neighbours, tree)
    u, r = _beams(P, origins_m)
    return Target(P, n, planarity, tree, None if labels is None else np.asarray(labels, np.int64), u, r)


def footprint_bias_m(range_m: np.ndarray, cos_incidence: np.ndarray, cfg: RegistrationConfig) -> np.ndarray:
    """The constant-fraction range bias Δr (m, > 0: the return reads nearer than the boresight point) of a
    Gaussian beam of full 1/e² divergence θ on a plane at incidence α (module docstring):
    Δr = (√(s² + σ_b²) − s)·√(−2 ln f), σ_b = R tan α θ/4, s = c τ_FWHM / (2·2√(2 ln 2))."""
    theta = 1e-3 * cfg.beam_divergence_mrad
    s = 299792458.0 * 1e-9 * cfg.pulse_fwhm_ns / (4.0 * np.sqrt(2.0 * np.log(2.0)))
    c = np.clip(np.abs(np.asarray(cos_incidence, float)), 1e-3, 1.0)
    sb = np.asarray(range_m, float) * np.sqrt(1.0 - c * c) / c * (0.25 * theta)
    return (np.sqrt(s * s + sb * sb) - s) * np.sqrt(-2.0 * np.log(cfg.cfd_fraction))


def footprint_variance_m2(net_m: np.ndarray, sum_sq_m2: np.ndarray, cfg: RegistrationConfig) -> np.ndarray:
    """The footprint model's contribution to each pair's residual variance (m²), from the pair's net
    predicted offset `net_m` = b_p − b_q and the sum of squares of its two offsets `sum_sq_m2` = b_p² + b_q²
    (b = Δr (n·u), the offset of a point along the pair's normal): with k = `footprint_model_error`, the
    closed form's relative error, k² (b_p − b_q)² when that error is common to both points of the pair
    (`footprint_error_form: common`: the same surface seen at the same incidence from two ranges) and
    k² (b_p² + b_q²) when each point's is independent (`independent` with k = 1: the default, the first
    fix's weight). docs/pipeline.md derives both and measures which one the model's error follows."""
    k2 = cfg.footprint_model_error ** 2
    if cfg.footprint_error_form == "common":
        return k2 * np.asarray(net_m, float) ** 2
    return k2 * np.asarray(sum_sq_m2, float)


def model_target(points_m: np.ndarray, normals: np.ndarray) -> Target:
    """A target with known normals (a surveyed model): every point a surface point."""
    P = np.ascontiguousarray(points_m, float)
    n = np.asarray(normals, float)
    return Target(P, n / np.linalg.norm(n, axis=1, keepdims=True), np.ones(len(P)), cKDTree(P))


def observed_directions(lam: np.ndarray, cfg: RegistrationConfig) -> np.ndarray:
    """Which eigen-directions (eigenvalues `lam`, ascending) count as observed (module docstring)."""
    lam_max = max(float(lam[-1]), 1e-300)
    with np.errstate(divide="ignore"):
        sig = 1.0 / np.sqrt(np.maximum(lam, 1e-300))
    return (lam >= cfg.min_eigen_ratio * lam_max) & (sig <= cfg.max_sigma_m)


def register(source_m: np.ndarray, target: Target, cfg: RegistrationConfig,
             source_origins_m: np.ndarray | None = None) -> Registration:
    """Point-to-plane ICP of `source_m` (N, 3) onto `target` (same frame); `source_origins_m` (N, 3): the
    sensor origin of each source point (for the footprint model); see the module docstring."""
    S0 = np.asarray(source_m, float)
    finite = np.all(np.isfinite(S0), axis=1)
    S0 = S0[finite]
    fp = cfg.footprint != "none" and cfg.beam_divergence_mrad > 0
    u_src, r_src = _beams(S0, None if (source_origins_m is None or not fp) else np.asarray(source_origins_m, float)[finite])
    # the model acts between two measured clouds only (a target made with origins): onto a surveyed model
    # (lidar_trn) the one-sided correction of the first-order model is not cancelled by the map's, and on
    # hdt1b it over-corrected the domes that carry the lateral information (docs/pipeline.md)
    fp_tgt = fp and target.beam_dirs is not None
    if not fp_tgt:
        u_src = r_src = None
    n_src = None
    if u_src is not None and len(S0) >= 3:
        # the incidence of both points of a pair is taken from the registered frame's own normals (PCA, as
        # the map's): it is the nearer and denser cloud when approaching, and a sparse map's normal
        # straddling two faces misjudges a grazing incidence, where the bias is steepest in it
        n_src, _ = estimate_normals(S0, cfg.normal_neighbours)
    c = S0.mean(axis=0) if len(S0) else np.zeros(3)
    L = float(np.sqrt(np.mean(np.sum((S0 - c) ** 2, axis=1)))) if len(S0) else 1.0
    L = max(L, 1e-3)
    R_tot = np.eye(3)
    t_tot = np.zeros(3)
    H = np.zeros((6, 6))
    lam, V = np.zeros(6), np.eye(6)
    obs = np.zeros(6, bool)
    n_pairs, rms, sigma, it, converged = 0, float("nan"), float("nan"), 0, False
    n_lab = 0 if target.labels is None or not len(target.labels) else int(target.labels.max()) + 1
    by_label = np.zeros((n_lab if target.labels is not None else 0, 6, 6))
    gate = cfg.max_correspondence_m  # on the point-to-plane residual; shrinks to gate_sigmas σ
    good = cfg.planarity_min
    seen: list[int] = []  # hashes of the last pair sets: a repeat within them is a limit cycle
    for it in range(1, cfg.max_iterations + 1):
        S = (S0 - c) @ R_tot.T + c + t_tot
        dist, j = target.tree.query(S, k=1, distance_upper_bound=cfg.max_correspondence_m)
        ok = np.isfinite(dist)
        ok[ok] &= target.planarity[j[ok]] >= good
        r_all = np.full(len(S), np.inf)
        r_all[ok] = np.einsum("ij,ij->i", target.normals[j[ok]], S[ok] - target.points_m[j[ok]])
        var_fp = np.zeros(len(S))
        if fp and (u_src is not None or fp_tgt):
            # the footprint offsets along the pair's normal n of the source point (its beam turned with the
            # correction) and of the target point; the measured residual is r - b_p + b_q (module docstring)
            nj = target.normals[j[ok]]
            b = np.zeros(int(ok.sum()))
            v = np.zeros(int(ok.sum()))
            n_inc = nj if n_src is None else n_src[ok] @ R_tot.T
            if u_src is not None:
                up = u_src[ok] @ R_tot.T
                bp = -footprint_bias_m(r_src[ok], np.einsum("ij,ij->i", n_inc, up), cfg) * np.einsum("ij,ij->i", nj, up)
                b += bp
                v += bp * bp
            if fp_tgt:
                uq = target.beam_dirs[j[ok]]
                bq = -footprint_bias_m(target.ranges_m[j[ok]], np.einsum("ij,ij->i", n_inc, uq), cfg) * np.einsum("ij,ij->i", nj, uq)
                b -= bq
                v += bq * bq
            if cfg.footprint == "correct":
                r_all[ok] -= b
            var_fp[ok] = footprint_variance_m2(b, v, cfg)
        ok &= np.abs(r_all) <= gate
        n_pairs = int(ok.sum())
        if n_pairs < cfg.min_pairs:
            converged = False
            break
        p, n = S[ok], target.normals[j[ok]]
        r = r_all[ok]
        pairs = np.where(ok, j, -1)
        J = np.hstack([n, np.cross(p - c - t_tot, n) / L])
        a = np.abs(r)
        w = np.where(a <= cfg.huber_m, 1.0, cfg.huber_m / np.maximum(a, 1e-30))
        # the footprint term of each pair's variance, relative to the range noise floor
        w = w / (1.0 + var_fp[ok] / cfg.range_sigma_m ** 2)
        Jw = J * w[:, None]
        A = Jw.T @ J
        b = -Jw.T @ r
        sigma = max(float(np.sqrt(np.sum(w * r * r) / max(np.sum(w) - 6, 1))), cfg.range_sigma_m)
        rms = float(np.sqrt(np.mean(r * r)))  # of the pairs used
        H = A / sigma ** 2
        if target.labels is not None:
            lab = target.labels[j[ok]]
            by_label = np.stack([Jw[lab == m].T @ J[lab == m] for m in range(int(target.labels.max()) + 1)]) / sigma ** 2
        lam, V = np.linalg.eigh(H)
        obs = observed_directions(lam, cfg)
        Vo = V[:, obs]
        x = Vo @ ((Vo.T @ (b / sigma ** 2)) / lam[obs]) if obs.any() else np.zeros(6)
        dtheta = x[3:] / L
        dR = Rotation.from_rotvec(dtheta).as_matrix()
        # the step rotates about the current centroid c + t_tot
        R_tot = dR @ R_tot
        t_tot = t_tot + x[:3]
        step = max(float(np.linalg.norm(x[:3])), float(np.linalg.norm(dtheta)) * L)
        gate = max(cfg.min_correspondence_m, min(gate, cfg.gate_sigmas * sigma))
        key = hash(pairs.tobytes())
        if step < cfg.convergence_m or key in seen:
            converged = True
            break
        seen = (seen + [key])[-CYCLE_MEMORY:]
    rotvec = Rotation.from_matrix(R_tot).as_rotvec()
    delta = np.concatenate([t_tot, rotvec])
    D = np.diag([1.0, 1.0, 1.0, L, L, L])
    info = D @ H @ D  # x = D delta
    return Registration(delta, c, L, info, lam, V, obs, len(S0), n_pairs, rms, sigma, it, converged, by_label)
