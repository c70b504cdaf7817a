import pytest

from pdfbench import models


@pytest.fixture(scope="session")
def cartpole():
    return models.cartpole()


@pytest.fixture(scope="session")
def ballbot():
    return models.ballbot()
