"""Other tools' data into scene folders: ZInD, Stanford 2D-3D-S, COLMAP, OpenSfM, pose files, and the
levelling of structure-from-motion models (``layoutmvs import``)."""
