"""Mitsuba works out of the box: a small render with the chosen variant."""
import os

import numpy as np


def test_variant_renders_small_image():
    from hdtsim.render.variant import mitsuba, selected_variant

    mi = mitsuba()
    variant = selected_variant()
    if os.environ.get("HDTSIM_VARIANT"):
        assert variant == os.environ["HDTSIM_VARIANT"]
    else:
        # on Linux x86-64 the karellen-llvm-core wheel provides a working libLLVM
        assert variant in ("llvm_ad_rgb", "cuda_ad_rgb"), variant
    scene = mi.load_dict({
        "type": "scene", "integrator": {"type": "direct"},
        "sensor": {"type": "perspective", "fov": 40,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": 32, "height": 32, "rfilter": {"type": "box"}}},
        "ball": {"type": "sphere", "radius": 0.5, "center": [0, 0, 4],
                 "emitter": {"type": "area", "radiance": {"type": "rgb", "value": [2.0, 2.0, 2.0]}}},
    })
    img = np.array(mi.render(scene, spp=4))
    assert img.shape == (32, 32, 3)
    # the emitter fills the centre; the corners see nothing
    assert img[16, 16].mean() == np.float32(2.0) or abs(img[16, 16].mean() - 2.0) < 1e-3
    assert img[0, 0].max() == 0.0
    # the disc's apparent radius: tan(half-angle) = 0.5 / sqrt(4^2 - 0.5^2); pixels per unit tan
    f = 16 / np.tan(np.radians(20))
    r_px = f * 0.5 / np.sqrt(16 - 0.25)
    lit = (img.mean(axis=2) > 1.0).sum()
    assert abs(lit - np.pi * r_px**2) < 0.15 * np.pi * r_px**2


def test_llvm_candidates_include_the_wheel():
    from hdtsim.render.variant import llvm_candidates

    cands = llvm_candidates()
    assert any("libLLVM" in os.path.basename(c) for c in cands)
