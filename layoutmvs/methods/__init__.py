"""Reconstruction methods: one plane per layout element of a view, from its image, sources and 2D layout.

What lives here:

* :mod:`~layoutmvs.methods.base`: the per-view interface (:class:`ViewInput`, :class:`ViewEstimate`)
  and option parsing (:func:`parse_options`);
* :mod:`~layoutmvs.methods.registry`: :func:`register_method`, :func:`make_method`,
  :func:`available_methods`, and third-party methods through the entry-point group
  ``layoutmvs.methods``; it imports a method's module only when the method is made;
* :mod:`~layoutmvs.methods.options`: the dataclass of each built-in method's options, plain data (no
  torch), so that the registry and the command-line parser load no network code;
* one module per built-in method: ``mono`` (:mod:`~layoutmvs.methods.mono`), ``mono-sp``
  (:mod:`~layoutmvs.methods.mono_sp`), ``photometric`` (:mod:`~layoutmvs.methods.photometric`), ``learned``
  (:mod:`~layoutmvs.methods.learned`) and ``mvsnet-pf`` (:mod:`~layoutmvs.methods.mvsnet_pf`), each
  re-exporting its options class; :mod:`~layoutmvs.methods.mvs_common` holds what the two learned ones share.

Imports: geometry, layout, data, models and systems (for checkpoints); never pipeline, fusion, eval,
bench or cli. The whole-scene loop that calls these methods is :mod:`layoutmvs.pipeline.reconstruct`.
"""

from .base import USER_SEMANTIC_CLASSES, Method, ViewEstimate, ViewInput, parse_options, user_pixel_weight
from .registry import (
    ENTRY_POINT_GROUP,
    MethodSpec,
    available_methods,
    make_method,
    method_spec,
    register_method,
    unregister_method,
)

__all__ = [
    "ViewInput",
    "ViewEstimate",
    "Method",
    "MethodSpec",
    "ENTRY_POINT_GROUP",
    "USER_SEMANTIC_CLASSES",
    "parse_options",
    "user_pixel_weight",
    "register_method",
    "unregister_method",
    "available_methods",
    "method_spec",
    "make_method",
]
