"""Evaluation: the paper's metrics and the scoring of reconstructions and of 2D layouts.

* :mod:`~layoutmvs.metrics`: depth RMSE, scale error, coherency, 2D / 3D IoU, delta1 (a leaf that
  systems may import: geometry and layout only);
* :mod:`~layoutmvs.eval.layout3d_eval`: a reconstruction folder against its scene (``layoutmvs evaluate``);
* :mod:`~layoutmvs.eval.layout_eval`: the layout network on a split (``layoutmvs evaluate-layout``).

Imports: methods and below; never pipeline, bench or cli.
"""
