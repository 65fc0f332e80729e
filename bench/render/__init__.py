"""The render stage: a clip filmed by a framed rig through physically rendered cameras.

- `bench.render.pipeline`: a pose sequence into frames (sub-frame times, the backend,
  distortion, sensor, EXR frames, PNG previews, GIFs): `render_frames`.
- `bench.render.shards`: rendered datasets in the cache (keys, locks, manifests, resuming,
  Dask shards): `build_rendered_dataset(s)`.
- backends `bench.render.mitsuba_backend` / `bench.render.raster_backend` (the scene file is parsed in `bench.config`),
  `bench.render.distortion`, `bench.render.sensor`, `bench.render.exr`.
"""

from __future__ import annotations

from .errors import RenderError
from .pipeline import RENDER_VERSION, frame_count, render_frames, sub_frame_times_s
from .shards import RenderRequest, build_rendered_dataset, build_rendered_datasets, render_shard, rendered_dataset_key

__all__ = [
    "RENDER_VERSION",
    "RenderError",
    "RenderRequest",
    "build_rendered_dataset",
    "build_rendered_datasets",
    "frame_count",
    "render_frames",
    "render_shard",
    "rendered_dataset_key",
    "sub_frame_times_s",
]
