import pytest
import torch

from scorecard.trainer.fake_env import FakeNavEnv, make_fake_vector_env  # noqa: F401

torch.set_num_threads(1)


@pytest.fixture
def fake_vector_env():
    return make_fake_vector_env
