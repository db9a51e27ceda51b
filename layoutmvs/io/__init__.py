"""Files in and out: bounded JSON, 16-bit PNG range maps, panorama images, output folders (staged, atomic,
with their manifest), file hashes, progress lines and resizing. Below every format; imports no format."""
