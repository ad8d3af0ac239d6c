"""Error budget of the LIDAR-aided flight trajectory (issue 18): which error source limits `lidar_aided`.

Runs chain.lidar_navigation on one run's recordings with the error sources switched on one at a time
and grades each result against the exact trajectory (truth/, which is why this is a benchmark and not
part of the pipeline) over the measurement window: position RMS / max (and per MRF axis: x lateral,
y up, z along track), attitude RMS, frames fed.

    python benchmarks/lidar_nav_budget.py RUN NF [--only 0,7] [--json FILE]
    python benchmarks/lidar_nav_budget.py RUN NF --imu-sources         # which IMU error dominates
    python benchmarks/lidar_nav_budget.py RUN NF --registration-error  # ICP's own error per frame
    python benchmarks/lidar_nav_budget.py RUN NF --footprint-diagnosis [NF2 ...]  # why (noise-free runs)
    python benchmarks/lidar_nav_budget.py RUN NF --footprint-pair-error [NF2 ...] # the model's error per pair

RUN: an hdt1b run (`hdtsim run hdt1b --seed 1 --stages target,simulate,scan --out RUN`); NF: the same seed
with the IMU errors and LIDAR noise off (`... --set instruments.imu.errors_on=false --set lidar.noise=false
--out NF`): its IMU record is then the exact increments and its LIDAR returns noise-free, on the same
trajectory and target (checked: the two exact trajectories must agree). The switches:
  imu     meas | exact      the IMU record (errors on, or the exact increments of NF)
  lidar   meas | nf         the LIDAR returns (with range noise, or NF's noise-free ones)
  start   survey | exact    the start pose: the sled survey (with its errors) or the exact rest pose
  align   meas | exact      the bench alignment of IMU and LIDAR: sensors/ (measured) or truth/ (exact)
  deskew  filter | exact    the frame's shape: deskewed with the filter's prediction, or with the exact
                            motion moved rigidly onto the filter's pose at the update epoch (so only
                            the within-frame distortion is removed)
and any pipeline override (--set-like dotted keys of PipelineConfig's lidar_nav / navigation).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hdtsim.core.frames import Pose  # noqa: E402
from hdtsim.core.rundir import RunDir  # noqa: E402
from hdtsim.core.sensors import read_alignment  # noqa: E402
from hdtsim.pipeline import chain  # noqa: E402
from hdtsim.pipeline import io as pio  # noqa: E402
from hdtsim.pipeline import lidar_nav  # noqa: E402
from hdtsim.pipeline.config import PipelineConfig  # noqa: E402
from hdtsim.validation.validate import _events, _exact_trajectory  # noqa: E402

# (name, switches, pipeline overrides): each row switches on one source, or changes one method choice
VARIANTS = [
    ("a: exact prediction, noise-free LIDAR", dict(imu="exact", lidar="nf", start="exact", align="exact"), {}),
    ("a + LIDAR range noise", dict(imu="exact", lidar="meas", start="exact", align="exact"), {}),
    ("a + start pose from the sled survey", dict(imu="exact", lidar="nf", start="survey", align="exact"), {}),
    ("a + measured alignment", dict(imu="exact", lidar="nf", start="exact", align="meas"), {}),
    ("b: noise-free IMU (survey, alignment, LIDAR noise on)", dict(imu="exact", lidar="meas"), {}),
    ("a + IMU errors", dict(imu="meas", lidar="nf", start="exact", align="exact"), {}),
    ("a + IMU errors, exact deskew", dict(imu="meas", lidar="nf", start="exact", align="exact", deskew="exact"), {}),
    ("all sources (the hdt1b case)", dict(imu="meas", lidar="meas"), {}),
    ("all, exact deskew", dict(imu="meas", lidar="meas", deskew="exact"), {}),
    ("all, relative pose fed as absolute (+anchor cov.)", dict(imu="meas", lidar="meas"),
     {"lidar_nav.relative_model": "absolute"}),
    ("all, translation only fed (rotation marginalised)", dict(imu="meas", lidar="meas"), {"lidar_nav.feed": "translation"}),
    ("all, map of 1 frame", dict(imu="meas", lidar="meas"), {"lidar_nav.map_frames": 1}),
    ("all, map of 5 frames", dict(imu="meas", lidar="meas"), {"lidar_nav.map_frames": 5}),
    ("all, map of every frame (11)", dict(imu="meas", lidar="meas"), {"lidar_nav.map_frames": 11}),
    ("all, covariance inflation 10", dict(imu="meas", lidar="meas"), {"lidar_nav.covariance_inflation": 10.0}),
    ("all, covariance inflation 1000", dict(imu="meas", lidar="meas"), {"lidar_nav.covariance_inflation": 1000.0}),
    ("all, no degeneracy handling (all 6 fed)", dict(imu="meas", lidar="meas"),
     {"lidar_nav.registration.min_eigen_ratio": 1e-12, "lidar_nav.registration.max_sigma_m": 100.0}),
    ("all, with the accelerometer error-matrix states (24-state filter)", dict(imu="meas", lidar="meas"),
     {"lidar_nav.accel_matrix_states": True}),
    ("a + IMU errors, 24-state filter", dict(imu="meas", lidar="nf", start="exact", align="exact"),
     {"lidar_nav.accel_matrix_states": True}),
    ("all, accel bias instability x10 in the filter", dict(imu="meas", lidar="meas"),
     {"navigation.accel_bias_instability_ug": 500.0}),
    ("a, footprint model off (the registration before the fix)", dict(imu="exact", lidar="nf", start="exact", align="exact"),
     {"lidar_nav.registration.footprint": "none"}),
    ("a, footprint as variance only (not corrected)", dict(imu="exact", lidar="nf", start="exact", align="exact"),
     {"lidar_nav.registration.footprint": "variance"}),
    ("all, footprint model off", dict(imu="meas", lidar="meas"), {"lidar_nav.registration.footprint": "none"}),
    ("all, footprint as variance only", dict(imu="meas", lidar="meas"), {"lidar_nav.registration.footprint": "variance"}),
    # the footprint model's own uncertainty in a pair's variance (docs/pipeline.md; the default: each
    # point's prediction², k = 1, independent): the correction taken as exact (k = 0), and one relative
    # error common to both points of a pair, k = 0.67 (the domes' stated over-prediction of up to 3x)
    ("a, footprint corrected, no variance (k = 0)", dict(imu="exact", lidar="nf", start="exact", align="exact"),
     {"lidar_nav.registration.footprint_model_error": 0.0}),
    ("all, footprint corrected, no variance (k = 0)", dict(imu="meas", lidar="meas"),
     {"lidar_nav.registration.footprint_model_error": 0.0}),
    ("a, footprint error common to a pair (k = 0.67)", dict(imu="exact", lidar="nf", start="exact", align="exact"),
     {"lidar_nav.registration.footprint_error_form": "common", "lidar_nav.registration.footprint_model_error": 0.67}),
    ("all, footprint error common to a pair (k = 0.67)", dict(imu="meas", lidar="meas"),
     {"lidar_nav.registration.footprint_error_form": "common", "lidar_nav.registration.footprint_model_error": 0.67}),
]


def _cfg(over: dict) -> PipelineConfig:
    tree: dict = {}
    for k, v in over.items():
        d = tree
        *head, last = k.split(".")
        for h in head:
            d = d.setdefault(h, {})
        d[last] = v
    return PipelineConfig(**tree)


def _window_errors(traj, exact, t0: float, t1: float):
    t = traj.t[(traj.t >= t0) & (traj.t < t1)]
    dp = traj.position_at(t) - exact.position_at(t)
    da = (exact.rotation_at(t).inv() * traj.rotation_at(t)).magnitude()
    return dp, da


def load(root: str):
    run = RunDir(root)
    return SimpleNamespace(run=run, imu=pio.read_imu(run), lidar=pio.read_lidar(run), survey=pio.read_survey(run),
                           sled=pio.read_run_sled_survey(run), align=pio.read_measured_alignment(run),
                           align_exact=read_alignment(run.truth / "alignment.json"), exact=_exact_trajectory(run),
                           events=_events(run))


def run_variant(R, NF, sw: dict, over: dict):
    cfg = _cfg(over)
    imu = R.imu if sw.get("imu", "meas") == "meas" else NF.imu
    lid = R.lidar if sw.get("lidar", "meas") == "meas" else NF.lidar
    align = R.align if sw.get("align", "meas") == "meas" else R.align_exact
    sled = R.sled
    if sw.get("start", "survey") == "exact":
        t0 = float(imu[0][0] - (imu[0][1] - imu[0][0]))
        sled = SimpleNamespace(T_mrf_bench=Pose(R.exact.rotation_at(np.array([t0]))[0],
                                                R.exact.position_at(np.array([t0]))[0]))
    saved = lidar_nav.deskew
    if sw.get("deskew", "filter") == "exact":
        T_imu_lidar_x = R.align_exact.poses["imu"].inverse() @ R.align_exact.poses["lidar"]
        T_bench_imu_x = R.align_exact.poses["imu"]

        def exact_shape(t_s, points_l_m, t_hist, C_hist, p_hist, T_imu_lidar):
            # the exact IMU poses at the fire times and at the epoch; the frame moved rigidly onto the
            # filter's epoch pose
            te = np.array([t_hist[-1]])
            tt = np.asarray(t_s, float)
            Rb, pb = R.exact.rotation_at(tt), R.exact.position_at(tt)
            Ri = Rb * T_bench_imu_x.rotation
            pi = Rb.apply(np.tile(T_bench_imu_x.translation_m, (len(tt), 1))) + pb
            exact_pts = Ri.apply(T_imu_lidar_x.apply(np.asarray(points_l_m, float))) + pi
            Rbe, pbe = R.exact.rotation_at(te), R.exact.position_at(te)
            Rie = (Rbe * T_bench_imu_x.rotation)[0]
            pie = Rbe.apply(T_bench_imu_x.translation_m[None])[0] + pbe[0]
            Rf = Rotation.from_matrix(C_hist[-1])
            return Rf.apply(Rie.inv().apply(exact_pts - pie)) + p_hist[-1]
        lidar_nav.deskew = exact_shape
    try:
        t_c = time.process_time()
        out, traj = chain.lidar_navigation("lidar_aided", *imu, lid, R.survey, sled, align, cfg)
        cpu = time.process_time() - t_c
    finally:
        lidar_nav.deskew = saved
    _, flight = chain.flight(*imu, sled, align, cfg)
    ev = R.events
    w = (ev["window_start"], ev["window_end"])
    dp, da = _window_errors(traj, R.exact, *w)
    fp, fa = _window_errors(flight, R.exact, *w)
    rms = lambda e: float(np.sqrt(np.mean(np.sum(np.atleast_2d(e.T).T ** 2, axis=1))))  # noqa: E731
    return {"pos_rms_m": rms(dp), "pos_max_m": float(np.linalg.norm(dp, axis=1).max()),
            "pos_rms_xyz_m": [float(np.sqrt(np.mean(dp[:, i] ** 2))) for i in range(3)],
            "att_rms_mrad": 1e3 * float(np.sqrt(np.mean(da ** 2))),
            "flight_pos_rms_m": rms(fp), "flight_pos_rms_xyz_m": [float(np.sqrt(np.mean(fp[:, i] ** 2))) for i in range(3)], "flight_att_rms_mrad": 1e3 * float(np.sqrt(np.mean(fa ** 2))),
            "fed": int(sum(f.fed for f in out.frames)), "frames": len(out.frames),
            "chi2_median": float(np.nanmedian([f.chi2_per_dof for f in out.frames if f.fed] or [np.nan])),
            "cpu_s": cpu}


def imu_sources(R, NF) -> None:
    """The IMU-alone window error of each drawn IMU error alone (truth/sled.json's imu_errors applied to
    NF's exact increments), exact start and alignment: which IMU error the LIDAR has to remove."""
    e = json.loads((R.run.truth / "sled.json").read_text())["imu_errors"]
    t, dth, dv = NF.imu
    dt = np.diff(np.r_[t[0] - (t[1] - t[0]), t])[:, None]
    bg, ba = np.array(e["gyro_bias_rad_s"]), np.array(e["accel_bias_m_s2"])
    Mg, Ma = np.array(e["gyro_matrix"]), np.array(e["accel_matrix"])
    t0 = float(t[0] - (t[1] - t[0]))
    sled = SimpleNamespace(T_mrf_bench=Pose(R.exact.rotation_at(np.array([t0]))[0], R.exact.position_at(np.array([t0]))[0]))
    cases = {"accelerometer turn-on bias": (dth, dv + ba * dt), "accelerometer scale factor + misalignment": (dth, dv @ Ma.T),
             "gyro turn-on bias": (dth + bg * dt, dv), "gyro scale factor + misalignment": (dth @ Mg.T, dv),
             "all four constants": (dth @ Mg.T + bg * dt, dv @ Ma.T + ba * dt), "the recorded IMU (every error)": R.imu[1:]}
    print("| IMU error alone (exact start, exact alignment) | window pos RMS (m) | x / y / z (m) | att RMS (mrad) |")
    print("|---|---|---|---|")
    for name, (a, b) in cases.items():
        _, fl = chain.flight(t, a, b, sled, R.align_exact, PipelineConfig())
        dp, da = _window_errors(fl, R.exact, R.events["window_start"], R.events["window_end"])
        print(f"| {name} | {np.sqrt(np.mean(np.sum(dp ** 2, 1))):.3f} | "
              f"{' / '.join(f'{v:.3f}' for v in np.sqrt(np.mean(dp ** 2, 0)))} | {1e3 * np.sqrt(np.mean(da ** 2)):.3f} |")


def registration_error(R) -> None:
    """Each frame deskewed with the exact trajectory and alignment and registered onto its exact
    predecessors (the map of `map_frames`): the correction is the registration's own error; printed
    with its observed-direction error normalised by the Hessian variance 1/λ (no inflation), without
    the footprint model (`footprint: none`, the registration before issue 18's fix) and with it (default)."""
    from hdtsim.pipeline.lidar_nav import frame_slices
    from hdtsim.pipeline.registration import make_target, register
    cfg = PipelineConfig().lidar_nav
    T_bl = R.align_exact.poses["lidar"]
    t = R.lidar[chain.LIDAR_T]
    pts, org = [], []
    for _, i in frame_slices(t, R.lidar["frame"]):
        if len(i) >= cfg.min_returns:
            tt = t[i]
            Rb, pb = R.exact.rotation_at(tt), R.exact.position_at(tt)
            pts.append(Rb.apply(T_bl.apply(R.lidar["points_l_m"][i])) + pb)
            org.append(Rb.apply(np.tile(T_bl.translation_m, (len(i), 1))) + pb)  # the LIDAR origin at each fire time
    print("| frame | returns | footprint | observed | converged | δt x / y / z (mm) | δθ x / y / z (mrad) | mean (z/σ)² per observed direction |")
    print("|---|---|---|---|---|---|---|---|")
    for k in range(1, len(pts)):
        for fp in ("none", "correct"):
            rc = cfg.registration.model_copy(update={"footprint": fp})
            m = slice(max(0, k - cfg.map_frames), k)
            reg = register(pts[k], make_target(np.vstack(pts[m]), rc, origins_m=np.vstack(org[m])), rc, org[k])
            U, S = reg.observed_projection()
            nz2 = (U.T @ reg.delta) ** 2 / S
            print(f"| {k} | {len(pts[k])} | {fp} | {reg.n_observed} | {reg.converged} | {' / '.join(f'{1e3 * v:.1f}' for v in reg.delta[:3])} | "
                  f"{' / '.join(f'{1e3 * v:.2f}' for v in reg.delta[3:])} | {float(np.mean(nz2)) if len(nz2) else float('nan'):.1f} |")


def _exactly_placed(root: str):
    """One noise-free run's returns placed with the exact trajectory and alignment: (the run's load(),
    its LIDAR table L and truth table T, k (T's row of each return), the returns `ret`, their LIDAR
    origins `org`, the pulses' exact boresight points `exact` (the truth hit range along each return's
    direction) and `ok` (finite exact points)), all in the MRF."""
    from hdtsim.core.lidar_schema import LIDAR_FILE, LIDAR_SCHEMA, LIDAR_TRUTH_FILE, LIDAR_TRUTH_SCHEMA
    from hdtsim.core.schemas import read_table

    X = load(root)
    L = read_table(X.run.root / LIDAR_FILE, LIDAR_SCHEMA)
    T = read_table(X.run.root / LIDAR_TRUTH_FILE, LIDAR_TRUTH_SCHEMA)
    k = np.searchsorted(T["pulse"], L["pulse"])
    T_bl = X.align_exact.poses["lidar"]
    t = L["t_s"]
    Pl = np.column_stack([L["x_l_m"], L["y_l_m"], L["z_l_m"]])
    Rb, pb = X.exact.rotation_at(t), X.exact.position_at(t)
    ret = Rb.apply(T_bl.apply(Pl)) + pb
    org = Rb.apply(np.tile(T_bl.translation_m, (len(t), 1))) + pb
    with np.errstate(invalid="ignore"):
        exact = Rb.apply(T_bl.apply(Pl / np.linalg.norm(Pl, axis=1, keepdims=True) * T["hit_range_m"][k][:, None])) + pb
    return X, L, T, k, ret, org, exact, np.all(np.isfinite(exact), axis=1)


def footprint_diagnosis(roots: list[str]) -> None:
    """The experiments behind the footprint model (docs/pipeline.md, "Error budget"), on noise-free runs:
    each return re-ranged to its pulse's exact boresight range (truth/lidar_truth.parquet) and placed with
    the exact pose must land on the truth hit point (placement check); then frames 5.. registered onto
    their `map_frames` exact predecessors with the returns, with the exact boresight points of the same
    pulses, with only the returns whose range error exceeds 2 cm replaced by their exact points, and with
    the footprint model; printed: the lateral (x) correction's mean / RMS over all frame pairs (mm)."""
    from hdtsim.pipeline.lidar_nav import frame_slices
    from hdtsim.pipeline.registration import make_target, register
    cfg = PipelineConfig().lidar_nav
    none = cfg.registration.model_copy(update={"footprint": "none"})
    rows: dict[str, list[float]] = {}
    for root in roots:
        X, L, T, k, ret, org, exact, ok = _exactly_placed(root)
        t = L["t_s"]
        hit = np.column_stack([T["hit_x_mrf_m"], T["hit_y_mrf_m"], T["hit_z_mrf_m"]])[k]
        print(f"{root}: exact boresight points vs truth hit points: max {np.abs(exact[ok] - hit[ok]).max():.1e} m")
        big = ok & (np.abs(L["range_m"] - T["hit_range_m"][k]) > 0.02)
        oracle = ret.copy()
        oracle[big] = exact[big]
        fr = [i[ok[i]] for _, i in frame_slices(t, L["frame"]) if len(i) >= cfg.min_returns]
        for label, P, rc, with_org in (("returns (footprint model off)", ret, none, False),
                                       ("exact boresight points of the same pulses", exact, none, False),
                                       ("returns, those > 2 cm off in range replaced by exact points", oracle, none, False),
                                       ("returns with the footprint model", ret, cfg.registration, True)):
            for j in range(5, len(fr)):
                m = np.concatenate(fr[max(0, j - cfg.map_frames):j])
                reg = register(P[fr[j]], make_target(P[m], rc, origins_m=org[m] if with_org else None), rc,
                               org[fr[j]] if with_org else None)
                rows.setdefault(label, []).append(1e3 * reg.delta[0])
    print(f"| registration of frames 5.. onto their exact predecessors ({len(roots)} run(s), "
          f"{len(next(iter(rows.values())))} frame pairs) | x mean (mm) | x RMS (mm) |")
    print("|---|---|---|")
    for label, v in rows.items():
        print(f"| {label} | {np.mean(v):+.2f} | {np.sqrt(np.mean(np.square(v))):.2f} |")


def footprint_pair_error(roots: list[str]) -> None:
    """How large is the footprint model's error in a pair's corrected residual? On noise-free runs, each
    frame's returns placed exactly and paired as the registration pairs them (nearest return of the
    `map_frames` exact predecessors within max_correspondence_m, planar map point, |residual| < 0.3 m);
    per pair the measured offsets along the pair's normal (return minus the pulse's exact boresight point,
    truth/lidar_truth.parquet) m_p, m_q against the closed form's b_p, b_q (incidence from the frame's own
    normals, as `register`); the corrected residual's error e = (m_p - m_q) - (b_p - b_q) compared with
    the two variance forms' σ: |b_p - b_q| (common) and √(b_p² + b_q²) (independent), pairs with offsets
    > 1 cm, mixed returns (|m| > 0.3 m: the echo from another surface than the boresight's) left out."""
    from hdtsim.pipeline.lidar_nav import frame_slices
    from scipy.spatial import cKDTree

    from hdtsim.pipeline.registration import estimate_normals, footprint_bias_m, make_target
    cfg = PipelineConfig().lidar_nav
    rc = cfg.registration
    rows = []
    for root in roots:
        X, L, T, k, ret, org, exact, ok = _exactly_placed(root)
        t = L["t_s"]
        fr = [i[ok[i]] for _, i in frame_slices(t, L["frame"]) if len(i) >= cfg.min_returns]
        for j in range(1, len(fr)):
            m = np.concatenate(fr[max(0, j - cfg.map_frames):j])
            tg = make_target(ret[m], rc, origins_m=org[m])
            d, q = tg.tree.query(ret[fr[j]], k=1, distance_upper_bound=rc.max_correspondence_m)
            g = np.isfinite(d)
            g[g] &= tg.planarity[q[g]] >= rc.planarity_min
            p_i, q_i, n = fr[j][g], m[q[g]], tg.normals[q[g]]
            n_inc = estimate_normals(ret[fr[j]], rc.normal_neighbours)[0][g]
            # the frame's surface variation λ_min / (λ_1 + λ_2 + λ_3) at p (Pauly, Gross & Kobbelt, "Efficient
            # simplification of point-sampled surfaces", IEEE Vis 2002: a curvature estimate; 0 on a plane)
            S = ret[fr[j]]
            _, nbr = cKDTree(S).query(S, k=rc.normal_neighbours)
            dev = S[nbr] - S[nbr].mean(axis=1, keepdims=True)
            ev = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", dev, dev))
            sv = (ev[:, 0] / np.maximum(ev.sum(axis=1), 1e-30))[g]
            sel = np.abs(np.einsum("ij,ij->i", n, ret[p_i] - ret[q_i])) < 0.3
            p_i, q_i, n, n_inc, sv = p_i[sel], q_i[sel], n[sel], n_inc[sel], sv[sel]
            b, meas, rng = [], [], []
            for i in (p_i, q_i):
                u = ret[i] - org[i]
                r = np.linalg.norm(u, axis=1)
                u /= r[:, None]
                b.append(-footprint_bias_m(r, np.einsum("ij,ij->i", n_inc, u), rc) * np.einsum("ij,ij->i", n, u))
                meas.append(np.einsum("ij,ij->i", n, ret[i] - exact[i]))
                rng.append(r)
            rows.append(np.column_stack([0.5 * (rng[0] + rng[1]), b[0], b[1], meas[0], meas[1], sv]))
    R, bp, bq, mp, mq, sv = np.vstack(rows).T
    e = (mp - mq) - (bp - bq)
    use = (np.hypot(bp, bq) > 0.01) & (np.abs(mp) < 0.3) & (np.abs(mq) < 0.3)
    print(f"| pairs with predicted offsets > 1 cm ({len(roots)} run(s)) | n | RMS b_p / b_q (mm) | RMS predicted / measured net (mm) | "
          f"median abs(e) / abs(b_p - b_q) | median abs(e) / √(b_p² + b_q²) | correlation of the two points' errors |")
    print("|---|---|---|---|---|---|---|")
    for label, s in (("all", use), ("range < 150 m", use & (R < 150)), ("150–300 m", use & (R >= 150) & (R < 300)),
                     ("> 300 m", use & (R >= 300)), ("planar at p (surface variation < 0.002)", use & (sv < 0.002)),
                     ("surface variation 0.002–0.03", use & (sv >= 0.002) & (sv < 0.03)),
                     ("curved or edge at p (surface variation ≥ 0.03)", use & (sv >= 0.03))):
        if s.sum() < 10:
            continue
        rms = lambda x: 1e3 * float(np.sqrt(np.mean(x[s] ** 2)))  # noqa: E731
        print(f"| {label} | {int(s.sum())} | {rms(bp):.1f} / {rms(bq):.1f} | {rms(bp - bq):.1f} / {rms(mp - mq):.1f} | "
              f"{np.median(np.abs(e[s]) / np.maximum(np.abs(bp - bq)[s], 1e-9)):.2f} | {np.median(np.abs(e[s]) / np.hypot(bp, bq)[s]):.2f} | "
              f"{np.corrcoef((mp - bp)[s], (mq - bq)[s])[0, 1]:.2f} |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("nf")
    ap.add_argument("--only", default=None, help="comma-separated row numbers (0-based)")
    ap.add_argument("--json", default=None, help="write the rows here")
    ap.add_argument("--imu-sources", action="store_true", help="only the IMU-alone error of each IMU error alone")
    ap.add_argument("--registration-error", action="store_true",
                    help="only the registration's own error per frame (exact deskew, exact map; RUN's and NF's LIDAR)")
    ap.add_argument("--footprint-diagnosis", nargs="*", default=None, metavar="NF2",
                    help="only the footprint experiments on NF (and these further noise-free runs)")
    ap.add_argument("--footprint-pair-error", nargs="*", default=None, metavar="NF2",
                    help="only the footprint model's error per pair on NF (and these further noise-free runs)")
    a = ap.parse_args(argv)
    if a.footprint_pair_error is not None:
        footprint_pair_error([a.nf, *a.footprint_pair_error])
        return 0
    if a.footprint_diagnosis is not None:
        footprint_diagnosis([a.nf, *a.footprint_diagnosis])
        return 0
    R, NF = load(a.run), load(a.nf)
    if a.imu_sources:
        imu_sources(R, NF)
        return 0
    if a.registration_error:
        for label, X in (("with range noise (RUN)", R), ("noise-free (NF)", NF)):
            print(label)
            registration_error(X)
        return 0
    tt = R.exact.t[(R.exact.t >= R.events["window_start"]) & (R.exact.t < R.events["window_end"])]
    diff = float(np.abs(R.exact.position_at(tt) - NF.exact.position_at(tt)).max())
    if diff > 1e-6:
        print(f"error: the two runs' exact trajectories differ by {diff:.3g} m: not the same seed and scenario")
        return 2
    rows = VARIANTS if a.only is None else [VARIANTS[int(i)] for i in a.only.split(",")]
    out = []
    print("| source | window pos RMS / max (m) | RMS x / y / z (m) | att RMS (mrad) | IMU-only pos RMS (m) (x / y / z) | gain | fed | χ² med |")
    print("|---|---|---|---|---|---|---|---|")
    for name, sw, over in rows:
        r = run_variant(R, NF, sw, over)
        out.append(dict(name=name, switches=sw, overrides=over, **r))
        x, y, z = r["pos_rms_xyz_m"]
        print(f"| {name} | {r['pos_rms_m']:.3f} / {r['pos_max_m']:.3f} | {x:.3f} / {y:.3f} / {z:.3f} | "
              f"{r['att_rms_mrad']:.3f} | {r['flight_pos_rms_m']:.3f} ({' / '.join(f'{v:.3f}' for v in r['flight_pos_rms_xyz_m'])}) | {r['flight_pos_rms_m'] / r['pos_rms_m']:.2f}x | "
              f"{r['fed']}/{r['frames']} | {r['chi2_median']:.2f} |", flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
