"""The six QA-2000 Q-flex accelerometers on the bench: point samples of the specific force along
each sensitive axis, f_i = e_z^T R_mrf_i^T (a_i + 2 w_ie x v_i - g(p_i)), with a turn-on bias, a
scale-factor error and white noise of density N (sigma = N sqrt(rate / 2) for the sampled band)."""
from __future__ import annotations

import numpy as np

from hdtsim.sled.alignment import BenchAlignment, bench_kinematics, sensor_kinematics
from hdtsim.sled.earth import Site

MICRO_G = 9.80665e-6


def exact_specific_force(traj, alignment: BenchAlignment, site: Site, t) -> np.ndarray:
    """(N, n_accel) specific force along every accelerometer's sensitive axis."""
    out = np.empty((len(t), len(alignment.accel_ids)))
    w_ie = site.omega_ie_mrf
    bench = bench_kinematics(traj, t)  # the trajectory evaluated once for the six sensors
    for j, T in enumerate(alignment.T_bench_accel):  # six sensors, each vectorised over time
        kin = sensor_kinematics(traj, T, t, bench)
        f = kin["acceleration_m_s2"] + 2.0 * np.cross(w_ie, kin["velocity_m_s"]) - site.gravity_mrf(kin["position_m"])
        axis = kin["rotation"].apply(np.tile([0.0, 0.0, 1.0], (len(t), 1)))
        out[:, j] = np.einsum("ij,ij->i", f, axis)
    return out


def simulate_qflex(traj, alignment: BenchAlignment, site: Site, qcfg, rng: np.random.Generator):
    t = traj.sample_times(qcfg.rate_hz)
    f = exact_specific_force(traj, alignment, site, t)
    m = f.shape[1]
    if qcfg.errors_on:
        bias = rng.standard_normal(m) * qcfg.bias_ug * MICRO_G
        sf = rng.standard_normal(m) * qcfg.scale_factor_ppm * 1e-6
        sigma = qcfg.noise_ug_per_sqrt_hz * MICRO_G * np.sqrt(qcfg.rate_hz / 2.0)
        meas = f * (1.0 + sf) + bias + rng.standard_normal(f.shape) * sigma
    else:
        bias, sf, meas = np.zeros(m), np.zeros(m), f.copy()
    return {"t_s": t, "specific_force_m_s2": meas, "exact_m_s2": f, "bias_m_s2": bias, "scale_factor": sf}
