"""The reference's wire format (swarmcore.trajectory): little-endian float64, whatever the fields hold.

A reference whose fields are integers or 32-bit floats (a formation of whole metres, a table read from
a file) still goes out as 6 x 2 little-endian doubles per tick: the agent unpacks exactly those.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

from swarmcore.formation import Reference
from swarmcore.trajectory import pack_reference, unpack_reference


@pytest.mark.parametrize("dtype", ["int64", "float32", ">f8"], ids=["int64", "float32", "big-endian"])
def test_a_reference_of_any_number_type_goes_out_as_little_endian_doubles(dtype):
    ticks = 2
    values = np.arange((ticks + 1) * 6 * 2).reshape(ticks + 1, 6, 2)  # 0, 1, 2, ... whole numbers: exact in every type
    ref = Reference(*(values[:, None, f, :].astype(dtype) for f in range(6)))  # one robot
    packed = pack_reference(ref, row=0)
    assert packed == struct.pack(f"<{values.size}d", *values.ravel().tolist())
    (x, y) = unpack_reference(packed, ticks=ticks)[2]
    assert (x.q_d, y.q_d, x.ddc, y.ddc) == (24.0, 25.0, 34.0, 35.0)  # tick 2: 24 + (field, axis) row-major
