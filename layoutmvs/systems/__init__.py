"""LightningModules and what inference needs of them: training systems, checkpoints, layout inference.

* :mod:`~layoutmvs.systems.layout`: :class:`LayoutSystem` (the monocular layout network + SP head);
* :mod:`~layoutmvs.systems.layout_model`: :class:`LayoutModel`, the same network as a plain ``nn.Module``
  (the same ``state_dict``): what inference and fine-tuning load, never importing ``pytorch_lightning``;
* :mod:`~layoutmvs.systems.mvlayout`: :class:`MVLayoutSystem` (MVLayoutNet's MVS module, the pixel
  MVSNet baseline);
* :mod:`~layoutmvs.systems.checkpoint`: safetensors checkpoints whose model config may build only the
  classes of :mod:`~layoutmvs.systems.registry` (``layoutmvs export-checkpoint``, ``convert-checkpoint``);
* :mod:`~layoutmvs.systems.layout_predict`: :class:`LayoutPredictor`, image -> 2D layout (+ room height).

Imports: models, data, layout, geometry and metrics; never methods, pipeline, bench, train or cli.
"""
