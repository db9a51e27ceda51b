"""The 2D room layout and its 3D meaning.

* :mod:`~layoutmvs.layout.layout2d`: :class:`Layout2D` (corners ``(u, v_ceiling, v_floor)`` in wall order);
* :mod:`~layoutmvs.layout.room_layout`: a 3D room -> its 2D layout in a panorama;
* :mod:`~layoutmvs.layout.lift`: 2D layout -> 3D (at a camera height, element planes, range maps);
* :mod:`~layoutmvs.layout.elements`: batched element tensors for the cost volumes;
* :mod:`~layoutmvs.layout.targets` and :mod:`~layoutmvs.layout.postprocess`: HorizonNet training
  targets and post-processing of network outputs.

Imports: geometry only.
"""
