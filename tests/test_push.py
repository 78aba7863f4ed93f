"""push.push_parameters refuses what would make its waits on the node unbounded or empty."""
from __future__ import annotations

import math

import pytest

from cylarm_tuner import push


@pytest.mark.parametrize('timeout', [math.nan, math.inf, -1.0, 0.0])
def test_a_timeout_that_bounds_nothing_is_refused_before_anything_starts(timeout):
    ok, reasons = push.push_parameters('/cylarm_controller', {}, timeout=timeout)
    assert not ok and reasons == [f'timeout {timeout:g} s: give a finite number of seconds > 0']
