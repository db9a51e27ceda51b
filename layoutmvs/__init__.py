"""layoutmvs: metric 3D room layouts from multi-view 360-degree panoramas (MVLayoutNet)."""

__version__ = "0.1.0"
