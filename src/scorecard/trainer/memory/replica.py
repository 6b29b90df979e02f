"""The training buffer in a rollout worker: a copy of the learner's, sent with the weights.

A pipelined worker (src/scorecard/trainer/collector.py) or a Ray actor collects the next rollout
while the learner updates. Its queries do not go to the learner's buffer: once the learner has
stored the last rollout's entries (after GAE, before its update), it sends the next request with
a snapshot of that buffer (the service's export format, the size of a shipped buffer.scorecard),
and the worker answers its rollout's queries from an embedded copy of it. So the rollout
retrieves from the buffer the inline collector's next rollout would retrieve from; only its
weights lag, one update. Nothing races: what the learner stores later reaches the worker with
the next request, never half-way through a rollout.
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
