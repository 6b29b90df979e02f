"""The training buffer in a rollout worker: a copy of the learner's, taken with the weights.

A pipelined worker (src/scorecard/trainer/collector.py) collects the next rollout while the
learner updates and fills its buffer. Its queries do not go to the learner's buffer: with each
(weights, plan) request the learner sends a snapshot of that buffer (the service's export
format, ~1.3 MB for 512 entries, a few ms each way), and the worker answers its rollout's
queries from an embedded copy of it. So the rollout the worker collects is the one the inline
collector would have collected with those weights and that buffer: both lag one update, the
buffer exactly as the weights (it holds the entries of the rollouts those weights had seen,
keyed as the learner had keyed them). Nothing races: the learner's stores during the update
reach the worker with the next request, never half-way through a rollout.
"""

from __future__ import annotations

from scorecard.client import MemoryClient

from ..agent import Agent
from ..config import TrainConfig
from ..rollout import RolloutStorage
from .runtime import TrainingMemory, training_memory


class BufferReplica:
    """A worker's rollout side of the memory: `TrainingMemory`'s queries over an embedded
    copy of the learner's buffer, replaced by `load` before each rollout."""

    def __init__(self, agent: Agent, cfg: TrainConfig, storage: RolloutStorage):
        self.memory = training_memory(agent, cfg, MemoryClient("memory://"))
        self.memory.attach(storage)

    def load(self, snapshot: bytes) -> None:
        """Replace the copy by `snapshot` (`snapshot_of` on the learner's side)."""
        self.memory.client.import_buffer(snapshot, name=self.memory.buffer, replace=True)

    def close(self) -> None:
        self.memory.client.close()


def snapshot_of(memory: TrainingMemory) -> bytes:
    """The learner's buffer as it is now, for `BufferReplica.load`."""
    return memory.client.export_buffer(memory.buffer)
