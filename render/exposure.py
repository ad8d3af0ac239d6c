"""Radiance to digital numbers: the camera equation, the point-spread function, shot and read noise,
the 8-bit ADC with saturation at 255, and the timing LED's defocus disk. Pure numpy/OpenCV.

Camera equation (on-axis, no vignetting): a pixel of area A = pitch^2 behind a lens of f-number N
and transmission T looking at a scene of radiance L receives the power L * T * A * pi / (4 N^2);
over the exposure t_exp it collects  e = QE * L * T * A * pi / (4 N^2) * t_exp / (h c / lambda)
electrons (plus the dark current). The PSF acts on the irradiance before the charge is collected;
the pixel's charge saturates at the full well (an interline CCD's anti-blooming drain removes the
excess, so no blooming streaks); dN = round(gain * e + black), clipped to 0..255.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

H_PLANCK = 6.62607015e-34
C_LIGHT = 299792458.0


def electrons_per_radiance_s(cam, exp_cfg) -> float:
    """Electrons per second per W/(m^2 sr) of scene radiance in one pixel (camera equation)."""
    photon_j = H_PLANCK * C_LIGHT / exp_cfg.wavelength_m
    power_per_radiance = exp_cfg.lens_transmission * cam.pixel_pitch_m ** 2 * math.pi / (4 * cam.f_number ** 2)
    return exp_cfg.quantum_efficiency * power_per_radiance / photon_j


def _gauss_kernel(sigma: float) -> np.ndarray:
    half = max(1, int(math.ceil(4.0 * sigma)))
    x = np.arange(-half, half + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return (k / k.sum()).astype(np.float32)


def _nonzero_box(img: np.ndarray, pad: int) -> tuple[slice, slice] | None:
    """The bounding box of an image's non-zero pixels grown by `pad` (clipped), or None if all zero."""
    rows = np.flatnonzero(img.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(img.any(axis=0))
    H, W = img.shape
    return (slice(max(0, rows[0] - pad), min(H, rows[-1] + pad + 1)),
            slice(max(0, cols[0] - pad), min(W, cols[-1] + pad + 1)))


def apply_psf(image: np.ndarray, psf_cfg, core_done: np.ndarray | None = None) -> np.ndarray:
    """The PSF on an image (float32, H x W; zero outside): the Gaussian core by a discrete separable
    convolution (plus `core_done`, an image the core was already applied to, exactly), then the halo:
    (1 - eta) core + eta (core * G_halo). Flux preserving. Only the bounding box of the non-zero
    pixels grown by the kernels' reach is filtered (outside it the result is exactly zero)."""
    img = np.ascontiguousarray(image, dtype=np.float32)
    kc = _gauss_kernel(psf_cfg.core_sigma_px)
    kh = _gauss_kernel(psf_cfg.halo_sigma_px) if psf_cfg.halo_fraction > 0 else np.zeros(1, np.float32)
    rc, rh = len(kc) // 2, len(kh) // 2
    src = img if core_done is None else (img != 0) | (np.asarray(core_done) != 0)
    box = _nonzero_box(src, rc + rh)
    out = np.zeros(img.shape, np.float32)
    if box is None:
        return out
    core = cv2.sepFilter2D(img[box], cv2.CV_32F, kc, kc, borderType=cv2.BORDER_CONSTANT)
    if core_done is not None:
        core = core + np.asarray(core_done, np.float32)[box]
    if psf_cfg.halo_fraction <= 0:
        out[box] = core
        return out
    halo = cv2.sepFilter2D(core, cv2.CV_32F, kh, kh, borderType=cv2.BORDER_CONSTANT)
    out[box] = (1.0 - psf_cfg.halo_fraction) * core + psf_cfg.halo_fraction * halo
    return out


def _psf_reach(psf_cfg) -> int:
    """How far (pixels) the PSF (core, then halo) carries a non-zero pixel: apply_psf's padding."""
    rc = len(_gauss_kernel(psf_cfg.core_sigma_px)) // 2
    rh = len(_gauss_kernel(psf_cfg.halo_sigma_px)) // 2 if psf_cfg.halo_fraction > 0 else 0
    return rc + rh


def _union_box(images, pad: int) -> tuple[slice, slice] | None:
    """The bounding box of the pixels non-zero in any of `images` (H x W, None skipped), grown by pad."""
    rows = cols = None
    for img in images:
        if img is None:
            continue
        r, c = img.any(axis=1), img.any(axis=0)
        rows, cols = (r, c) if rows is None else (rows | r, cols | c)
    if rows is None or not rows.any():
        return None
    return _nonzero_box(np.outer(rows, cols), pad)


def expected_electrons(radiance, cam, exp_cfg, psf_cfg, extra_e: np.ndarray | None = None) -> np.ndarray:
    """Mean collected electrons per pixel (before saturation) of a render.digicam.RadianceImage (or a
    plain H x W mean-radiance image), plus `extra_e` electrons (the LED) through the same PSF.

    The arithmetic runs on the bounding box of the non-zero inputs grown by the PSF's reach (outside it
    every pixel is the dark charge): apply_psf then finds, inside that box, the same non-zero box of
    the electrons, grown and clipped the same way, as on the whole image, so it filters the same
    array and the result is the whole-image computation's, bit for bit (test)."""
    k = np.float32(electrons_per_radiance_s(cam, exp_cfg) * exp_cfg.exposure_s)
    dark = np.float32(exp_cfg.dark_current_e_per_s * exp_cfg.exposure_s)
    if hasattr(radiance, "binned"):
        binned, core = radiance.binned, radiance.core
    else:
        binned, core = np.asarray(radiance, np.float32), None
    box = _union_box([binned, core, extra_e], _psf_reach(psf_cfg))
    out = np.full(binned.shape, dark, np.float32)
    if box is None:  # nothing lit: the PSF of zeros is zeros
        return out
    b = binned[box] * k
    c = core[box] * k if core is not None else None
    if extra_e is not None:
        b = b + extra_e[box]
    out[box] = apply_psf(b, psf_cfg, c) + dark
    return out


def _dn(e: np.ndarray, exp_cfg) -> np.ndarray:
    return np.clip(np.floor(exp_cfg.gain_dn_per_e * e + exp_cfg.black_level_dn + 0.5), 0, 255)


_TABLES: dict = {}


def _poisson_pmf(n: np.ndarray, lam: float) -> np.ndarray:
    """scipy.stats.poisson.pmf(n, lam) for n >= 0, lam >= 0, by its own formula
    exp(xlogy(n, lam) - gammaln(n + 1) - lam) (bit-identical), without importing scipy.stats."""
    from scipy.special import gammaln, xlogy

    return np.exp(xlogy(n, lam) - gammaln(n + 1) - lam)


def background_dn_table(lam: float, exp_cfg) -> tuple[np.ndarray, np.ndarray]:
    """The exact distribution of the dN of a pixel with mean `lam` electrons (small): Poisson shot
    noise, the full well, Gaussian read noise, gain, black, rounding and clipping. (values, CDF)."""
    key = (lam, exp_cfg.full_well_e, exp_cfg.black_level_dn, exp_cfg.gain_dn_per_e, exp_cfg.read_noise_e)
    tab = _TABLES.get(key)  # one read: another thread (the digicam's finishing threads) may clear it
    if tab is not None:
        return tab
    from scipy.special import ndtr

    n = np.arange(int(lam + 12 * math.sqrt(lam) + 40))
    pn = _poisson_pmf(n, lam)
    e = np.minimum(n, exp_cfg.full_well_e).astype(np.float64)
    ks = np.arange(256, dtype=np.float64)
    lo = (ks - exp_cfg.black_level_dn - 0.5) / exp_cfg.gain_dn_per_e  # dN = k  <=>  lo <= e < hi
    hi = (ks - exp_cfg.black_level_dn + 0.5) / exp_cfg.gain_dn_per_e
    lo[0], hi[-1] = -np.inf, np.inf
    if exp_cfg.read_noise_e > 0:
        s = exp_cfg.read_noise_e
        pk = (ndtr((hi[None, :] - e[:, None]) / s) - ndtr((lo[None, :] - e[:, None]) / s))
    else:
        pk = ((e[:, None] >= lo[None, :]) & (e[:, None] < hi[None, :])).astype(float)
    p = pn @ pk
    keep = np.flatnonzero(p > 0)
    vals, p = keep.astype(np.uint8), p[keep]
    cdf = np.cumsum(p)
    tab = (vals, cdf / cdf[-1])
    if len(_TABLES) > 64:
        _TABLES.clear()
    _TABLES[key] = tab
    return tab


def _fill_background(out: np.ndarray, vals: np.ndarray, cdf: np.ndarray, rng: np.random.Generator) -> None:
    """Fill `out` (flat) with independent draws from the discrete distribution (vals, cdf): every pixel
    gets the most likely value, then the others are placed at the events of a Bernoulli process with
    the probability q of 'not the most likely value' (geometric gaps) and drawn from the rest of the
    distribution. The same law as one draw a pixel, with about q * N draws instead of N."""
    p = np.diff(np.r_[0.0, cdf])
    mode = int(np.argmax(p))
    out[:] = vals[mode]
    q = 1.0 - p[mode]
    N = out.size
    if q <= 1e-15 or N == 0:
        return
    pos, last = [], -1
    while last < N - 1:
        gaps = rng.geometric(q, size=int(N * q + 6 * math.sqrt(N * q) + 16))
        pp = last + np.cumsum(gaps)
        pos.append(pp)
        last = int(pp[-1])
    pos = np.concatenate(pos)
    pos = pos[pos < N]
    rest = np.delete(np.arange(len(vals)), mode)
    pr = np.cumsum(p[rest])
    out[pos] = vals[rest][np.minimum(np.searchsorted(pr / pr[-1], rng.random(len(pos)), side="right"), len(rest) - 1)]


def digitize(mean_e: np.ndarray, exp_cfg, rng: np.random.Generator) -> np.ndarray:
    """8-bit digital numbers: Poisson shot noise, the full well, Gaussian read noise, gain, black.

    At night most pixels see only the dark current (the image's smallest value): those are drawn
    from their exact dN distribution (background_dn_table, _fill_background); every other pixel
    gets its own Poisson and Gaussian draws."""
    m = np.asarray(mean_e)
    flat = m.ravel()
    out = np.empty(flat.shape, np.uint8)
    lam0 = float(flat.min()) if flat.size else 0.0
    fg = np.flatnonzero(flat != flat.dtype.type(lam0)) if flat.size else np.zeros(0, np.int64)
    if len(fg) < 0.75 * flat.size and 0.0 <= lam0 < 100.0:
        vals, cdf = background_dn_table(lam0, exp_cfg)
        _fill_background(out, vals, cdf, rng)
    else:
        fg = np.arange(flat.size)
    lam = np.minimum(flat[fg].astype(np.float64), 4.0 * exp_cfg.full_well_e)  # saturated either way
    e = rng.poisson(np.maximum(lam, 0.0)).astype(np.float64)
    e = np.minimum(e, exp_cfg.full_well_e)
    if exp_cfg.read_noise_e > 0:
        e += rng.normal(0.0, exp_cfg.read_noise_e, size=e.shape)
    out[fg] = _dn(e, exp_cfg).astype(np.uint8)
    return out.reshape(m.shape)


def noiseless_dn(mean_e: np.ndarray, exp_cfg) -> np.ndarray:
    """The expected dN (float) without noise, for thresholds and checks."""
    e = np.minimum(np.asarray(mean_e, np.float64), exp_cfg.full_well_e)
    return np.clip(exp_cfg.gain_dn_per_e * e + exp_cfg.black_level_dn, 0, 255)


def led_electrons(cam, exp_cfg, led_cfg, lit_fraction: float, supersample: int = 4) -> np.ndarray | None:
    """The LED's defocus disk in electrons (H x W float32), or None when unlit or out of view.

    An LED at camera-frame point P (z metres before the lens), focused at infinity, images to a disk
    of diameter D f / (z - f) on the sensor (D = f / N) centred on P's chief ray; the disk carries
    the LED's flux L * pi r^2 / z^2 (its solid angle) spread evenly."""
    if lit_fraction <= 0:
        return None
    x, y, z = led_cfg.position_cam_m
    f = cam.focal_length_m
    diam_px = cam.aperture_m * f / max(z - f, 1e-6) / cam.pixel_pitch_m
    radius_px = 0.5 * diam_px
    uv = cam.normalized_to_pixels(np.array([x / z]), np.array([y / z]))[0]
    u0, v0 = uv
    W, H = cam.width_px, cam.height_px
    i0, i1 = int(max(0, math.floor(v0 - radius_px - 1))), int(min(H, math.ceil(v0 + radius_px + 2)))
    j0, j1 = int(max(0, math.floor(u0 - radius_px - 1))), int(min(W, math.ceil(u0 + radius_px + 2)))
    if i0 >= i1 or j0 >= j1:
        return None
    # flux of the LED in "pixel-radiance" units: L * solid angle / pixel solid angle
    omega_led = math.pi * (led_cfg.radius_m / z) ** 2
    omega_pix = 1.0 / (cam.fx * cam.fy)
    flux_pix_radiance = led_cfg.radiance_w_per_m2_sr * omega_led / omega_pix
    k = electrons_per_radiance_s(cam, exp_cfg) * exp_cfg.exposure_s
    per_px_e = flux_pix_radiance * k * lit_fraction / (math.pi * radius_px ** 2)
    s = supersample
    off = (np.arange(s) + 0.5) / s - 0.5
    vv = np.arange(i0, i1)[:, None, None, None] + off[None, None, :, None]
    uu = np.arange(j0, j1)[None, :, None, None] + off[None, None, None, :]
    cover = (((uu - u0) ** 2 + (vv - v0) ** 2) <= radius_px ** 2).mean(axis=(2, 3))
    out = np.zeros((H, W), np.float32)
    out[i0:i1, j0:j1] = (cover * per_px_e).astype(np.float32)
    return out


def lit_fraction(t_start: float, exposure_s: float, t_on: float | None, duration_s: float) -> float:
    """The fraction of the exposure [t_start, t_start + exposure_s] during which the LED is lit."""
    if t_on is None:
        return 0.0
    a = max(t_start, t_on)
    b = min(t_start + exposure_s, t_on + duration_s)
    return min(1.0, max(0.0, b - a) / exposure_s)
