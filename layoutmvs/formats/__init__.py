"""This project's file formats: the in-memory scene and the scene folder, 2D layout files, the rules every
reader applies, and the reconstruction folder's typed records (docs/design.md)."""
