"""Fixtures shared by the tests."""

import pytest

import envs


@pytest.fixture(params=sorted(envs.ROBOTS))
def robot_name(request) -> str:
    return request.param
