"""HTML reports of reconstructions: ``layoutmvs report`` (and the demo's ``OUT/report/``).

* :mod:`~layoutmvs.report.collect`: the reconstructions, their scene and truth, read and checked;
* :mod:`~layoutmvs.report.figures`: the pictures (matplotlib, Agg);
* :mod:`~layoutmvs.report.html`: the static page (no script, no network);
* :mod:`~layoutmvs.report.build`: :func:`~layoutmvs.report.build.write_report`.

Layer 7 (docs/design.md): imports fusion, eval and below; :mod:`layoutmvs.pipeline` (the demo) imports it.
"""
