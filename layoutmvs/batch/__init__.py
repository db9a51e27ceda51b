"""Batch reconstruction of many scene folders through Hydra's launchers (``layoutmvs batch``)."""
