"""Fixtures the controller tests share: the paper robot's chain and the circle's start grasp."""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.model.ik import grasp_configuration
from mjspace.model.kinematics import ChainModel
from mjspace.robot.description import paper_robot

TARGET = np.array([2.0, 0.0, 0.0])  # the circle's start [m]


@pytest.fixture(scope="module")
def chain():
    return ChainModel(paper_robot())


@pytest.fixture(scope="module")
def theta0(chain):
    """The minimum-norm grasp of the target at TARGET (base at the origin)."""
    return grasp_configuration(chain, TARGET, n_seeds=8)[0]
