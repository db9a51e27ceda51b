"""This project's file formats: the in-memory scene and the scene folder, 2D layout files, the rules every
reader applies (``validate``), and the reconstruction folder: its typed records (``record_types``), their
rules (``record_rules``) and its one reader and writer (``reconstruction_io``) (docs/design.md)."""
