# Multi-view samples from a folder of synthetic scene folders (layoutmvs.data.multiview).
# Splits are by a hash of each scene's metadata seed (its name when it has none): stable when
# scenes are added. Only the training loader shuffles and augments.
_target_: layoutmvs.data.datamodule.MultiViewDataModule
root: data/synthetic
num_sources: 2
height: 128
batch_size: 4
num_workers: 2
view_selection: nearest   # nearest | random (training only; val/test always nearest)
allow_fewer: true         # drop references with fewer than num_sources room-mates (listed in dataset.skipped)
splits: [0.8, 0.1, 0.1]
split_salt: ""
augment: true
augment_roll: true
augment_flip: true
augment_photometric: true
flip_prob: 0.5
augment_stretch: 0.0     # probability of HorizonNet's pano stretch (k in [1, 2], or 1/k), world-consistent
augment_colour: false    # per-view white balance + saturation jitter
augment_nadir: 0.0       # per-view probability of erasing the nadir (a tripod's place)
cache: true               # resized arrays kept in memory per worker
cache_dir: null           # e.g. data/cache/synthetic-128: on-disk .npz per scene
range_resize: nearest     # nearest | min (min of valid values per block)
seed: 0
pin_memory: false
persistent_workers: true  # only applies when num_workers > 0
drop_last: false
val_root: null            # a folder of scene folders that is the whole val split (e.g. a fixed benchmark)
test_root: null
