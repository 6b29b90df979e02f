"""Upcoming episodes prepared ahead in a helper process: their start/goal draw and goal field.

Most of an episode start is the goal's fast-marching field (scikit-fmm holds the GIL, so a
thread could not overlap it with stepping). With `prefetch=True` the vector env hands each
world's next episodes (two ahead) to one helper process as soon as the current one starts.
For training draws the helper draws the episode itself (world i's k-th episode depends only on
(seed, i, k), so drawing it early changes nothing), after building the training map pool once
(its own map cache: what a warm env has); for a fixed list, it computes the goal fields of the
episodes a few places ahead. When the episode starts, its field is installed in the goal-field
cache and the start finds it there; where the helper has not answered yet (its start-up, a
busy machine), the env computes it itself. The helper computes exactly what the env would
have: episodes, fields and trajectories are the same, the work moves to another core.

The helper is a fresh interpreter, not a fork of a process that may hold torch or numba
threads; it exits when its pipe closes.
"""

from __future__ import annotations

import fcntl
import os
import pickle
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Hashable
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from .config import SimConfig
from .episodes import Episode, cached_map, episode_map, goal_field, mixed_family, training_draw


def _put(conn: Connection, obj: Any) -> None:
    conn.send_bytes(pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL))


def _get(conn: Connection) -> Any:
    return pickle.loads(conn.recv_bytes())


# An answer (a goal field) is ~100 KB, more than a default pipe holds (64 KB): the helper would
# block in mid-answer until the env next reads. With 1 MiB a step's worth of answers fits.
_PIPE_BYTES = 1 << 20


def _widen(fd: int) -> None:
    """Grow a pipe's buffer where the platform allows it (Linux; up to its pipe-max-size)."""
    if hasattr(fcntl, "F_SETPIPE_SZ"):
        try:
            fcntl.fcntl(fd, fcntl.F_SETPIPE_SZ, _PIPE_BYTES)
        except OSError:  # above this machine's limit: the default size still works, slower
            pass


class EpisodePrefetcher:
    """One helper process answering requests by rank; answers are kept until taken.

    `submit_draw(key, seed, world, count, rank)` asks for a training episode and its goal
    field, `submit_field(key, episode)` for the goal field of a given episode. The helper answers
    the lowest rank first, oldest first within a rank; `promote(key)` moves a request to rank 0
    (its world's next episode is now the one it needs next). `take(key)` returns (episode or
    None, distance grid) if the helper has answered; if the helper is computing it right now,
    it waits for it (less than computing it again); else None and the request is cancelled: the
    env then computes it itself, which costs what it would have cost without a helper, where
    waiting could cost more (a helper behind by several requests). `forget()` drops every
    request not taken yet (a reset: new seed, new list). `warm_training_maps()` has the helper
    build the training map pool first (answered before any later request).
    """

    def __init__(self, cfg: SimConfig):
        child_reads, parent_writes = os.pipe()
        parent_reads, child_writes = os.pipe()
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _HELPER, str(child_reads), str(child_writes)], pass_fds=(child_reads, child_writes)
        )
        os.close(child_reads)
        os.close(child_writes)
        _widen(parent_reads)
        _widen(parent_writes)
        self._recv = Connection(parent_reads, writable=False)
        self._send = Connection(parent_writes, readable=False)
        self._put(cfg.model_dump(mode="json"))
        self._tokens: dict[Hashable, int] = {}  # key -> token of its request in flight
        self._answers: dict[int, tuple[str, Any]] = {}  # token -> (status, answer)
        self._sent = 0
        self._warm_token: int | None = None  # the map-pool request, kept across forget()
        self._warm_done = False
        self._working_on: int | None = None  # the token the helper said it has started
        self.hits = 0  # takes the helper had answered
        self.waits = 0  # of those, takes that waited for the helper to finish it
        self.misses = 0  # takes it had not (computed by the env)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._tokens

    def submit_draw(self, key: Hashable, seed: int | None, world: int, count: int, rank: int = 0) -> None:
        self._submit(key, rank, ("draw", seed, world, count))

    def submit_field(self, key: Hashable, episode: Episode, rank: int = 0) -> None:
        self._submit(key, rank, ("field", episode))

    def promote(self, key: Hashable) -> None:
        token = self._tokens.get(key)
        if token is not None and token not in self._answers:
            self._put(("promote", token))

    def warm_training_maps(self) -> None:
        if self._warm_token is None:
            self._sent += 1
            self._put((self._sent, -1, ("maps",)))
            self._warm_token = self._sent

    def _submit(self, key: Hashable, rank: int, request: tuple) -> None:
        if key in self._tokens:
            raise KeyError(f"{key!r} is already asked of the prefetch helper")
        self._sent += 1
        self._put((self._sent, rank, request))
        self._tokens[key] = self._sent

    def _put(self, obj: Any) -> None:
        try:
            _put(self._send, obj)
        except OSError as exc:
            raise RuntimeError(f"prefetch helper exited (code {self._proc.poll()})") from exc

    def forget(self) -> None:
        for token in self._tokens.values():
            if token not in self._answers:
                self._put(("cancel", token))
        self._tokens.clear()
        self._answers.clear()

    def _drain(self, timeout: float | None = 0.0) -> None:
        """Keep every answer that has arrived (waiting up to `timeout` s for the first; None:
        until it comes)."""
        wanted = set(self._tokens.values()) | {self._warm_token}
        while self._recv.poll(timeout):
            timeout = 0.0
            try:
                got, status, payload = _get(self._recv)
            except EOFError as exc:
                raise RuntimeError(f"prefetch helper exited (code {self._proc.poll()})") from exc
            if status == "started":
                self._working_on = got
            elif got == self._warm_token:
                self._warm_done = True
            elif got in wanted:  # else cancelled, or asked before a forget()
                self._answers[got] = (status, payload)

    def collect(self) -> None:
        """Read the answers that have arrived (once a step), so that the helper does not wait
        on a full pipe until the next episode start."""
        self._drain()

    def take(self, key: Hashable) -> tuple[Episode | None, np.ndarray] | None:
        if key not in self._tokens:
            raise KeyError(f"nothing was asked of the prefetch helper under {key!r}")
        self._drain()
        token = self._tokens[key]
        if token not in self._answers and self._working_on == token:
            self.waits += 1
            while token not in self._answers:
                self._drain(timeout=None)
        del self._tokens[key]
        if token not in self._answers:
            self.misses += 1
            self._put(("cancel", token))
            return None
        self.hits += 1
        status, payload = self._answers.pop(token)
        if status == "error":
            raise RuntimeError(f"prefetch helper failed on {key!r}:\n{payload}")
        return payload

    def settle(self, timeout: float = 300.0) -> None:
        """Wait until every request in flight is answered (tests; warm-ups before timing)."""
        deadline = time.monotonic() + timeout
        while any(t not in self._answers for t in self._tokens.values()) or (
            self._warm_token is not None and not self._warm_done
        ):
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"prefetch helper did not answer in {timeout:.0f} s")
            self._drain(left)

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                _put(self._send, None)
                self._proc.wait(30.0)
            except (OSError, subprocess.TimeoutExpired):
                self._proc.kill()
                self._proc.wait(5.0)
        self._send.close()
        self._recv.close()


# Maps the helper builds ahead at most (the env's map cache holds as many); a larger pool is
# built as its episodes are drawn.
MAP_POOL_WARM_LIMIT = 512


def _answer(cfg: SimConfig, request: tuple) -> tuple[Episode | None, np.ndarray | None]:
    kind, *args = request
    if kind == "maps":  # the training pool, into this process's map cache (as sample_episode)
        for seed in range(min(cfg.map_pool_size, MAP_POOL_WARM_LIMIT)):
            family = cfg.map_family if cfg.map_family != "mixed" else mixed_family(seed)
            cached_map(family, seed, tuple(cfg.map_size), cfg.grid_resolution, cfg.robot_radius)
        return None, None
    if kind == "draw":
        ep = training_draw(cfg, *args)
        return ep, goal_field(episode_map(ep, cfg), ep.goal, cfg.robot_radius).distance
    (ep,) = args
    return None, goal_field(episode_map(ep, cfg), ep.goal, cfg.robot_radius).distance


# The helper's entry: the package's copy of this module, so that Episode pickles by one name.
_HELPER = (
    "import sys; from scorecard.simulator.prefetch import helper_main; helper_main(int(sys.argv[1]), int(sys.argv[2]))"
)


def helper_main(read_fd: int, write_fd: int) -> None:
    """Answer requests lowest rank first, oldest first within a rank; before each, read what
    else has come in, so that a cancelled request is skipped instead of computed late, and a
    promoted one is not answered after lower-ranked ones. Each answer is preceded by a
    "started" message, so that the env knows which request is being computed."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the env's owner shuts the helper down
    recv = Connection(read_fd, writable=False)
    send = Connection(write_fd, readable=False)
    queue: dict[int, tuple[int, tuple]] = {}  # token -> (rank, request)
    try:
        cfg = SimConfig.model_validate(_get(recv))
        while True:
            while not queue or recv.poll(0):
                msg = _get(recv)
                if msg is None:
                    return
                if msg[0] == "cancel":
                    queue.pop(msg[1], None)
                elif msg[0] == "promote":
                    if msg[1] in queue:
                        queue[msg[1]] = (0, queue[msg[1]][1])
                else:
                    token, rank, request = msg
                    queue[token] = (rank, request)
            token = min(queue, key=lambda t: (queue[t][0], t))
            _, request = queue.pop(token)
            _put(send, (token, "started", None))
            try:
                _put(send, (token, "ok", _answer(cfg, request)))
            except Exception:  # noqa: BLE001 - the env raises it when it takes the answer
                _put(send, (token, "error", traceback.format_exc()))
    except (EOFError, OSError):  # the env's process is gone
        pass
    finally:
        send.close()
        recv.close()
