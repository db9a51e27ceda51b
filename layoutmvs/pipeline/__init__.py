"""Whole-scene pipelines: reconstruct a scene folder, and the demo (generate -> every method -> table).

* :mod:`~layoutmvs.pipeline.reconstruct`: validate -> per view -> write (``layoutmvs reconstruct``);
* :mod:`~layoutmvs.pipeline.demo`: synthetic rooms through every method, evaluated and fused
  (``layoutmvs demo``, ``layoutmvs fuse --bench``).

Imports: everything below (geometry, layout, data, models, systems, methods, fusion, eval); never
bench or cli.
"""
