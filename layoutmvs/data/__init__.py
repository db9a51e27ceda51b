"""What training reads: multi-view samples of scene folders, their augmentation and stretch, the MVS batch, the
Lightning data module (docs/design.md, "Package layers"). Nothing is imported eagerly: import the submodule."""
