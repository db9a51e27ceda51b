"""nn.Modules and tensor functions, tensor in and tensor out (no losses' bookkeeping, no logging).

The layout network (:mod:`~layoutmvs.models.layout_net`), the room-height head (``scale_head``), the
MVS module (:mod:`~layoutmvs.models.mvs`) and its hypothesis grids (:mod:`~layoutmvs.models.hypotheses`:
range or scale relative to the 2D layout, shared with the photometric mode), semantic / attention
confidences (``confidence``), the plane fit of the MVSNet baseline (``plane_fit``), the training-free photometric cost
(:mod:`~layoutmvs.models.photometric`; its settings, :class:`~layoutmvs.models.photometric_config.PhotometricConfig`,
plain data without torch), the
scale rule shared by the multi-view methods (``scale_rule``) and the losses.

Imports: geometry, layout and data; never systems or above.
"""
