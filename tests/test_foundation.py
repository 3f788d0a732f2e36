"""Shared foundation: config lookup and the paper-coordinate state type."""

import numpy as np
import pytest
from wip_msgs_py.paths import ConfigNotFoundError, config_dir, config_path
from wip_msgs_py.state import FullState


def test_config_dir_found():
    assert (config_dir() / "robots").is_dir()


def test_missing_config_file_raises_typed_error():
    with pytest.raises(ConfigNotFoundError):
        config_path("robots", "no_such_robot.urdf")


def test_full_state_lengths_checked():
    s = FullState(x=0.0, psi=0.0, x0=0.0, y0=0.0, q=np.zeros(17), nu=np.zeros(19))
    assert s.q_dot.shape == (17,) and s.psi_dot == 0.0
    p = FullState(x=1.0, psi=0.0, x0=1.0, y0=0.0, q=np.zeros(6), nu=np.arange(7.0), planar=True)
    assert p.x_dot == 0.0 and p.q_dot[0] == 1.0
    with pytest.raises(ValueError):
        FullState(x=0.0, psi=0.0, x0=0.0, y0=0.0, q=np.zeros(6), nu=np.zeros(7))
