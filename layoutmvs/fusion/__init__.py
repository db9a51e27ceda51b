"""Fusion of per-view metric layouts into one scene per room (paper Sec. 3.5), and its export.

* :mod:`~layoutmvs.fusion.fuse`: :func:`~layoutmvs.fusion.fuse.fuse_records` (rooms, element clusters,
  fused planes) and :func:`~layoutmvs.fusion.fuse.fuse_reconstruction` (``layoutmvs fuse``);
* :mod:`~layoutmvs.fusion.export`: the fused scene as a Wavefront OBJ mesh and an SVG floor plan.

Imports: methods (records from estimates) and below; never eval, pipeline, bench or cli.
"""
