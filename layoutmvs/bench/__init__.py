"""Benchmarks that print JSON (``layoutmvs bench geometry | render | infer | photometric``): speed, memory.

Measured side by side:

* :mod:`~layoutmvs.bench.geometry`: the layout homography against the sphere sweep (time, peak RSS);
* :mod:`~layoutmvs.bench.render`: synthetic panoramas per second;
* :mod:`~layoutmvs.bench.infer`: the learned method's seconds per view;
* :mod:`~layoutmvs.bench.photometric`: the training-free photometric method's seconds per view;

and :mod:`~layoutmvs.bench.ablation`, the table of a training sweep's run folders
(``layoutmvs ablation-table``).

Imports: anything of layoutmvs but cli.
"""
