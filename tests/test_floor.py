"""Tests for episode.replay, the open-loop replay of an effort sequence through the plant."""
import numpy as np
import pytest

from cylarm_controller_node import schema
from cylarm_tuner import episode


def test_replay_is_the_closed_loop_episode():
    """An episode's applied efforts, replayed open loop, give its states and f bit for bit."""
    sc = episode.Scenario(duration=2.0)
    ep = episode.run_episode(schema.controller_params(schema.defaults('smc')), sc)
    rp = episode.replay(ep.u, sc)
    np.testing.assert_array_equal(rp.q[:-1], ep.q)
    np.testing.assert_array_equal(rp.u, ep.u)
    assert rp.metrics.cost == ep.metrics.cost
    with pytest.raises(ValueError, match='shape'):
        episode.replay(ep.u[:-1], sc)
