# The configs of `layoutmvs batch` (a Hydra config root of its own: pkg://layoutmvs.conf.batch).
