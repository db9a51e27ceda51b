# Multi-view samples from a folder of synthetic scene folders (layoutmvs.data.multiview).
# Splits are by a hash of each scene's metadata seed (its name when it has none): stable when
# scenes are added. Only the training loader shuffles and augments.
_target_: layoutmvs.data.datamodule.MultiViewDataModule
root: data/synthetic
num_sources: 2
height: 128
batch_size: 4
num_workers: 2
seed: 0
val_root: null            # a folder of scene folders that is the whole val split (e.g. a fixed benchmark)
test_root: null

samples:
  _target_: layoutmvs.data.datamodule.SampleConfig
  view_selection: nearest # nearest | random (training only; val/test always nearest)
  allow_fewer: true       # drop references with fewer than num_sources room-mates (listed in dataset.skipped)
  cache: true             # resized arrays kept in memory per worker
  cache_dir: null         # e.g. data/cache/synthetic-128: on-disk .npz per scene
  range_resize: nearest   # nearest | min (min of valid values per block)

split:
  _target_: layoutmvs.data.datamodule.SplitConfig
  fractions: [0.8, 0.1, 0.1]
  salt: ""

loader:
  _target_: layoutmvs.data.datamodule.LoaderConfig
  pin_memory: false
  persistent_workers: true  # only applies when num_workers > 0
  drop_last: false

# The training set's augmentation (null: none).
augment:
  _target_: layoutmvs.data.augment.Augment
  roll: true
  flip: true
  flip_prob: 0.5
  photometric: true
  stretch_prob: 0.0       # probability of HorizonNet's pano stretch (k in [1, 2], or 1/k), world-consistent
  colour: false           # per-view white balance + saturation jitter
  nadir_prob: 0.0         # per-view probability of erasing the nadir (a tripod's place)
