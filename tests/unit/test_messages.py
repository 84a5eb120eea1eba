"""Port value messages: the per-port encoder writes the bytes of encode_value."""

import math

import numpy as np
import pytest

from twin.core.component import PortSpec
from twin.core.messages import decode_value, encode_value, value_encoder

POSE = PortSpec("tip2em", ("x_mm", "y_mm", "z_mm", "qx", "qy", "qz", "qw"), "Pose")
ODD = [0.1, 2.0 / 3.0, 1e16, -0.0, 1e-7, 5.0, 123456789.125]


@pytest.mark.parametrize(
    "values",
    [ODD, [math.nan, math.inf, -math.inf, 0.0, 1.0, -1.5, 2.0**-1074]],
)
def test_value_encoder_writes_the_bytes_of_encode_value(values):
    value = np.array(values)
    for stamp in (0, 4_000_000, 2**62, np.int64(7)):
        assert value_encoder(POSE)(stamp, value) == encode_value(POSE, stamp, value)


def test_value_encoder_of_a_field_named_stamp_ns_and_of_a_wrong_size():
    odd = PortSpec("odd", ("stamp_ns", "value"), "Vector")
    value = np.array([1.0, 2.0])
    assert value_encoder(odd)(5, value) == encode_value(odd, 5, value)
    assert decode_value(POSE, value_encoder(POSE)(9, np.array(ODD)))[1].tolist() == ODD
    with pytest.raises(ValueError):
        value_encoder(POSE)(9, np.zeros(3))
