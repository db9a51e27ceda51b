"""The safetensors prefix both user-file readers check before the library opens a file."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from safetensors.numpy import save_file

from layoutmvs.io.safetensors_prefix import read_prefix


def test_a_real_file_is_plausible_and_its_length_is_the_header(tmp_path):
    path = tmp_path / "a.safetensors"
    save_file({"x": np.zeros(3, dtype=np.float32)}, str(path), metadata={"k": "v"})
    raw = path.read_bytes()
    p = read_prefix(path)
    assert p.file_bytes == len(raw)
    assert p.header_bytes == int.from_bytes(raw[:8], "little")
    assert raw[8 : 8 + p.header_bytes].decode().lstrip().startswith("{")  # the declared length is the JSON
    assert p.fits and p.plausible and not p.pickled


@pytest.mark.parametrize(
    "data, fits, pickled",
    [
        (pickle.dumps({"a": 1}), False, True),  # a bare pickle
        (b"PK\x03\x04" + b"\x00" * 40, False, True),  # a torch.save zip
        (b"\x05\x00", False, False),  # shorter than a length
        ((10**9).to_bytes(8, "little") + b"{}", False, False),  # a length beyond the file
    ],
)
def test_what_is_not_safetensors(tmp_path, data, fits, pickled):
    path = tmp_path / "f.bin"
    path.write_bytes(data)
    p = read_prefix(path)
    assert (p.fits, p.plausible, p.pickled) == (fits, False, pickled)


def test_a_header_length_starting_with_0x80_is_not_a_pickle(tmp_path):
    header = b"{" + b" " * (0x80 - 2) + b"}"  # 128 bytes: the length's first byte is 0x80, as a pickle's
    path = tmp_path / "f.safetensors"
    path.write_bytes(len(header).to_bytes(8, "little") + header)
    p = read_prefix(path)
    assert p.head[:1] == b"\x80" and p.plausible and not p.pickled
