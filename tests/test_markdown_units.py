"""A time in report prose carries its unit only when there is a number."""

import math

import pytest

from pdfbench.reports.markdown import MISSING, ms, us

pytestmark = pytest.mark.fast


def test_a_missing_time_is_written_without_a_unit():
    assert us(31.8e-6, ".1f", unit=True) == "31.8 us"
    assert ms(0.0111, ".1f", unit=True) == "11.1 ms"
    assert us(math.nan, ".1f", unit=True) == MISSING
    assert ms(None, ".1f", unit=True) == MISSING
    assert us(31.8e-6, ".1f") == "31.8"
