"""Fixtures of the controller tests: the paper robot's chain and the circle's starting grasp."""

from __future__ import annotations

import pytest

from controller_states import TARGET
from mjspace.model.ik import grasp_configuration
from mjspace.model.kinematics import ChainModel
from mjspace.robot.description import paper_robot


@pytest.fixture(scope="session")
def chain():
    """The paper robot's analytical chain model."""
    return ChainModel(paper_robot())


@pytest.fixture(scope="session")
def theta0(chain):
    """The minimum-norm grasp at the circle's start (controller_states.TARGET)."""
    return grasp_configuration(chain, TARGET, n_seeds=8)[0]
