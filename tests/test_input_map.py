"""The input map B is checked where every system is built, not only in from_lagrangian."""

import casadi as ca
import numpy as np
import pytest

from pdfbench.models import build_model
from pdfbench.validation import InputTypeError

pytestmark = pytest.mark.fast


def _build(B):
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    M = ca.SX(ca.DM([[2.0, 0.0], [0.0, 1.0]]))
    M[0, 1] = M[1, 0] = ca.cos(q[1])
    h = ca.vertcat(0.0, -9.81 * ca.sin(q[1]))
    return build_model("toy", {}, {}, ("s", "th"), ("m", "rad"), "F", "N", q, dq, M, h, B)


@pytest.mark.parametrize(
    "B", ["ab", b"ab", (1.0,), (1.0, 2.0, 3.0), (True, 0.0), (1j, 0.0), None, 5, np.ones((2, 2))]
)
def test_build_model_refuses_a_bad_input_map_in_one_line(B):
    with pytest.raises(InputTypeError, match="B must be a pair of real numbers") as e:
        _build(B)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("B", [(1.0, 0.0), [1, 0], np.array([1.0, 0.0])])
def test_build_model_accepts_a_real_pair(B):
    assert _build(B).B == (1.0, 0.0)
