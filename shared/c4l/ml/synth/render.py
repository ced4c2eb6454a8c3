"""Render a scene in a domain: raster, physical lighting, sensor, labels and captions in one SynthSample."""

from __future__ import annotations

import numpy as np

from . import captions, domains, visibility
from . import params as domain_params
from .alloc import keep_freed_heap
from .raster import rasterize
from .sample import SynthSample
from .scene import Scene
from .spec import DOMAINS, SynthInputError


def render(
    scene: Scene,
    domain: str,
    rng: np.random.Generator,
    params: domain_params.Params | None = None,
    file_name: str | None = None,
) -> SynthSample:
    """Render `scene` in `domain`; the same scene renders in every domain (clean/foggy pairs share labels).

    `params` fixes the domain's physical parameters (e.g. ``FogParams(beta=0.08, ...)``); by default they
    are drawn from `rng`, which also draws the sensor noise, precipitation and captions.
    """
    if domain not in DOMAINS:
        raise SynthInputError(f"unknown domain {domain!r}: render one of {', '.join(DOMAINS)}")
    keep_freed_heap()
    raster = rasterize(scene)
    if params is None:
        params = domain_params.sample_params(domain, rng, raster)
    elif not isinstance(params, domain_params.PARAMS[domain]):
        raise SynthInputError(f"params for {domain!r} must be {domain_params.PARAMS[domain].__name__}")
    image, extra = domains.shade(domain, raster, scene, params, rng)
    kept = [scene.objects[int(i)] for i in raster.kept]
    texts = captions.caption_set(captions.template_key(domain, params), kept, rng)
    meta = {"domain": domain, **domain_params.params_meta(params), **extra}
    seen = visibility.object_visibility(image, raster.instances, raster.boxes)
    meta["objects"] = [
        {
            "kind": o.kind,
            "view": o.view,
            "z": round(o.z, 2),
            "visible": round(float(raster.visible[i]), 3),
            "visibility": v,
        }
        for i, o, v in zip(raster.kept.tolist(), kept, seen, strict=True)
    ]
    meta["captions"] = texts
    return SynthSample(
        file_name=file_name or f"{domain}_000000.png",
        image=image,
        boxes=raster.boxes,
        labels=raster.labels,
        depth=raster.depth,
        domain=domain,
        meta=meta,
        captions=texts,
        instances=raster.instances,
        visibility=seen,
    )
