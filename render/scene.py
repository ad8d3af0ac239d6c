"""The Mitsuba view of the scene model (core.scene_model), shared by every optical sensor.

Every target part becomes one Mitsuba shape, so `shape_index` of a (preliminary) intersection
maps to the part through `SceneBundle.shape_part_id` (scene.shapes() order). Hemispheres and light
fixtures can be traced as analytic spheres (mode "analytic": the half of a hemisphere's sphere
behind the board face is hidden inside the board and van) or as the CadQuery mesh ("mesh").

Dr.Jit's LLVM variant works in float32: the scene lives in a render frame shifted from the MRF,
p_render = p_mrf - origin_mrf_m (default: the wall's near-bottom corner), which keeps coordinates
small near the target.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from hdtsim.render.variant import mitsuba
from hdtsim.core.scene_model import SceneModel

@dataclass(frozen=True)
class SceneBundle:
    scene: Any  # mitsuba Scene
    origin_mrf_m: np.ndarray  # (3,) p_render = p_mrf - origin_mrf_m
    shape_part_id: np.ndarray  # (n_shapes,) int32: part id of scene.shapes()[k]
    part_kind: dict[int, str]
    part_name: dict[int, str]
    reflectance_1064: np.ndarray  # (max_part_id + 1,) Lambertian reflectance by part id (0: nothing)
    hemisphere_mode: str
    light_part_ids: np.ndarray  # part ids of light fixtures, in target.json light order
    model: SceneModel | None = None  # the scene model this is a view of
    extra: dict = field(default_factory=dict)


def _mi_mesh(mi, name: str, vertices: np.ndarray, faces: np.ndarray):
    m = mi.Mesh(name, len(vertices), len(faces), has_vertex_normals=False)
    params = mi.traverse(m)
    # flat buffers, in the buffer type the variant uses (works for scalar and vectorised variants)
    vp, fc = params["vertex_positions"], params["faces"]
    params["vertex_positions"] = type(vp)(np.ascontiguousarray(vertices, dtype=np.float32).ravel())
    params["faces"] = type(fc)(np.ascontiguousarray(faces, dtype=np.uint32).ravel())
    params.update()
    return m


_SCENE_CACHE: dict[tuple, SceneBundle] = {}
_SCENE_CACHE_SIZE = 2


def build_scene(model: SceneModel, *,
                hemisphere_mode: Literal["analytic", "mesh"] = "analytic",
                lights_emit: bool = False, light_radiance_scale: float = 1.0,
                ground: bool = True, albedo_scale: float = 1.0, origin_mrf_m: np.ndarray | None = None,
                extra_objects: dict[str, Any] | None = None) -> SceneBundle:
    """The Mitsuba view of the scene model: one shape per part (an analytic sphere for hemispheres
    and light fixtures in "analytic" mode, else the part's CAD triangles), plus the model's ground.
    `lights_emit` makes the light fixtures area emitters (for the camera) with the model's radiance
    (times `light_radiance_scale`); `albedo_scale` dims the visible-band albedo of every surface, the
    ground included (0: a night scene that reflects nothing); `extra_objects` are added as they are
    (sensors, emitters).

    Built once per process: a model that carries its target build's content key (`model.key`, made
    by targets.build) is cached with every argument that shapes the scene (the last
    _SCENE_CACHE_SIZE of them), so the LIDAR, the digicam and the cases of a campaign worker that
    share a target share one Mitsuba scene (read-only to all of them). A model without a key, or
    `extra_objects` (not hashable by content), is built each call."""
    key = None
    if model.key and not extra_objects:
        origin_key = None if origin_mrf_m is None else tuple(np.asarray(origin_mrf_m, float).tolist())
        key = (model.key, len(model.parts), model.ground is not None, tuple(np.asarray(model.origin_mrf_m, float).tolist()),
               hemisphere_mode, bool(lights_emit), float(light_radiance_scale), bool(ground), float(albedo_scale),
               origin_key)
        hit = _SCENE_CACHE.get(key)
        if hit is not None:
            return hit
    bundle = _build_scene(model, hemisphere_mode=hemisphere_mode, lights_emit=lights_emit,
                          light_radiance_scale=light_radiance_scale, ground=ground, albedo_scale=albedo_scale,
                          origin_mrf_m=origin_mrf_m, extra_objects=extra_objects)
    if key is not None:
        while len(_SCENE_CACHE) >= _SCENE_CACHE_SIZE:
            _SCENE_CACHE.pop(next(iter(_SCENE_CACHE)))
        _SCENE_CACHE[key] = bundle
    return bundle


def _build_scene(model: SceneModel, *, hemisphere_mode, lights_emit, light_radiance_scale, ground, albedo_scale,
                 origin_mrf_m, extra_objects) -> SceneBundle:
    mi = mitsuba()
    origin = np.asarray(origin_mrf_m if origin_mrf_m is not None else model.origin_mrf_m, float)
    mesh = model.mesh

    def bsdf(albedo_rgb) -> dict[str, Any]:
        a = np.clip(np.asarray(albedo_rgb, float) * albedo_scale, 0, 1)
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": a.tolist()}}

    objects: dict[str, Any] = {"type": "scene"}
    for p in model.parts:
        key = f"part_{p.part_id:05d}"
        if p.analytic(hemisphere_mode):
            obj: Any = {"type": "sphere", "center": (p.sphere_center_mrf_m - origin).tolist(),
                        "radius": float(p.sphere_radius_m), "bsdf": bsdf(p.albedo_rgb)}
        else:
            if len(p.triangles) == 0:
                continue
            f = mesh.faces[p.triangles]
            used, inv = np.unique(f.ravel(), return_inverse=True)
            obj = _mi_mesh(mi, key, mesh.vertices_m[used] - origin, inv.reshape(-1, 3))
            obj.set_bsdf(mi.load_dict(bsdf(p.albedo_rgb)))
        if p.kind == "light" and lights_emit:
            rad = p.radiance_w_per_m2_sr or 1.0
            emit = {"type": "area", "radiance": {"type": "rgb", "value": [rad * light_radiance_scale] * 3}}
            if isinstance(obj, dict):
                obj["emitter"] = emit
            else:
                raise ValueError("light emitters need hemisphere_mode='analytic' (lights as analytic spheres)")
        objects[key] = obj
    g = model.ground
    if ground and g is not None:
        h = g.half_size_m
        # a square of the desert floor at y = g.y_mrf_m, facing up
        objects[f"part_{g.part_id:05d}"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([0.0 - origin[0], -origin[1] + g.y_mrf_m,
                                                          g.centre_z_mrf_m - origin[2]])
            @ mi.ScalarTransform4f().rotate([1, 0, 0], -90) @ mi.ScalarTransform4f().scale([h, h, 1]),
            "bsdf": bsdf(g.albedo_rgb),
        }
    if extra_objects:
        objects.update(extra_objects)
    scene = mi.load_dict(objects)
    shape_part = []
    for s in scene.shapes():
        sid = s.id()
        shape_part.append(int(sid.split("_")[1]) if sid.startswith("part_") else 0)
    kinds, names = model.part_kind, model.part_name
    if not ground and g is not None:
        kinds.pop(g.part_id, None)
        names.pop(g.part_id, None)
    return SceneBundle(scene=scene, origin_mrf_m=origin, shape_part_id=np.asarray(shape_part, np.int32),
                       part_kind=kinds, part_name=names, reflectance_1064=model.reflectance_by_part(),
                       hemisphere_mode=hemisphere_mode, light_part_ids=model.light_part_ids.copy(), model=model)
