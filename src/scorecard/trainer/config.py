"""Typed training configuration, validated by pydantic and read from YAML or TOML.

One `TrainConfig` holds everything a run needs; the resolved copy is written beside every
checkpoint so a run can be reproduced (or resumed) from its own directory.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Strict(BaseModel):
    # Typos in config files must fail loudly, not be silently ignored.
    model_config = ConfigDict(extra="forbid")


class AgentConfig(_Strict):
    """Sizes of the PPO-GRU agent (paper, "A memory-augmented RL agent")."""

    hidden_size: int = Field(192, ge=8, description="GRU hidden state size d")
    scan_channels: tuple[int, int, int] = (16, 32, 32)
    scan_features: int = 128
    scan_max_range: float = Field(8.0, gt=0, description="ranges are divided by this and clipped")
    goal_features: int = 32
    odom_features: int = 32
    action_embed: int = 16
    human_dim: int = Field(32, description="token width of the human encoder")
    human_heads: int = 2
    human_features: int = 64
    extra_features: int = Field(0, ge=0, description="size of the optional extra GRU input (memory)")
    num_actions: int = 29
    stop_action: int = 0
    stop_logit_init: float = Field(
        -2.0,
        description="initial actor bias of STOP: a random policy ends episodes rarely "
        "(p ~ 0.5%/step instead of 1/29), so early episodes explore and resets stay cheap",
    )


class PPOConfig(_Strict):
    """PPO hyperparameters. Defaults follow Habitat DD-PPO where the paper is silent."""

    num_envs: int = Field(16, ge=1)
    num_steps: int = Field(128, ge=2, description="rollout length per env")
    total_steps: int = Field(2_000_000, ge=1, description="env steps over all envs")
    learning_rate: float = 2.5e-4
    anneal_lr: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    update_epochs: int = 2
    num_minibatches: int = Field(2, ge=1, description="minibatches over environments")
    bptt_len: int | None = Field(None, description="truncated-BPTT chunk length; None replays the whole rollout")
    norm_adv: bool = True
    clip_coef: float = 0.2
    clip_vloss: bool = True
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    hidden_history: int = Field(8, ge=1, description="hidden states kept across rollouts (h_{t-k})")

    @model_validator(mode="after")
    def _divisible(self) -> PPOConfig:
        if self.num_envs % self.num_minibatches:
            raise ValueError("num_envs must be divisible by num_minibatches")
        if self.bptt_len is not None and self.num_steps % self.bptt_len:
            raise ValueError("num_steps must be divisible by bptt_len")
        return self


class StageConfig(_Strict):
    """One curriculum stage: `steps` env steps with rho_max ramped linearly start -> end.

    rho_max = 0 means no crowd at all (the paper's pre-training on an empty world).
    """

    name: str
    steps: int = Field(ge=1)
    rho_max: float = Field(ge=0)
    rho_max_end: float | None = Field(None, ge=0, description="ramp target; None keeps rho_max")
    allow_stop: bool = Field(
        True,
        description="False masks the STOP action: a navigator warm-up in which a fresh "
        "policy cannot learn to end every episode at once (see docs/trainer.md)",
    )


class EnvConfig(_Strict):
    """Simulator settings: `sim` is passed to the simulator's SimConfig (validated there), for
    training and evaluation alike; the failed-STOP terms are the simulator's reward terms too,
    set only in the worlds the run trains in (src/scorecard/trainer/envs.py `training_sim_overrides`)."""

    sim: dict[str, Any] = Field(default_factory=dict)
    curriculum: list[StageConfig] = Field(default_factory=list)
    failed_stop_penalty: float = Field(
        0.0,
        ge=0,
        description="training-only shaping: subtracted from the reward when STOP "
        "ends an episode without success (not in the paper's reward; see docs/trainer.md); "
        "the training worlds' SimConfig.failed_stop_penalty",
    )
    failed_stop_penalty_per_m: float = Field(
        0.0,
        ge=0,
        description="training-only shaping: a failed STOP also costs this much per "
        "metre of geodesic distance left, so giving up far from the goal forfeits the progress "
        "reward it still owes (see docs/trainer.md); the training worlds' "
        "SimConfig.failed_stop_penalty_per_m",
    )
    step_period_s: float = Field(
        0.0,
        ge=0,
        description="every step of the training worlds takes at least this many "
        "seconds of wall time (the worlds of one process stepping together), as robots at a "
        "control period or a remote simulator would; the simulation itself is unchanged. "
        "0: as fast as the CPU allows. Evaluation is never paced",
    )

    @model_validator(mode="after")
    def _training_only_terms_stay_out_of_sim(self) -> EnvConfig:
        inside = sorted({"failed_stop_penalty", "failed_stop_penalty_per_m"} & set(self.sim))
        if inside:
            raise ValueError(
                f"set env.{inside[0]}, not env.sim.{inside[0]}: the penalty shapes "
                "training only, and evaluation plays env.sim as it is"
            )
        return self


class RayConfig(_Strict):
    """The Ray cluster that `run.collector: ray` collects on (docs/cluster.md)."""

    address: str | None = Field(
        None,
        description="a running cluster (host:port of its head, or auto); None: start "
        "a local Ray instance in this process",
    )
    workers: int = Field(1, ge=1, description="rollout actors; ppo.num_envs worlds are split evenly between them")
    cpus_per_worker: float = Field(1.0, gt=0, description="CPUs Ray reserves per actor")
    max_restarts: int = Field(
        3, ge=0, description="restarts of an actor that died; its rollout is collected again on the restarted one"
    )


class RunConfig(_Strict):
    seed: int = 1
    torch_threads: int = Field(1, ge=1, description="2 shared cores: 1 thread avoids contention")
    sim_threads: int = Field(
        1,
        ge=1,
        description="threads of the simulator's parallel crowd kernels; more than one "
        "per process only pays on an otherwise idle machine (spinning threads of two processes "
        "on 2 cores measured a 10x slowdown)",
    )
    sim_prefetch: bool = Field(
        False,
        description="prepare each world's next episode (its start/goal draw and goal "
        "field, most of an episode start) in a helper process on another core; the same "
        "episodes and numbers",
    )
    compile_acting: bool = Field(
        False,
        description="the rollout's decisions through torch.compile (src/scorecard/trainer/acting.py): "
        "about half the forward's cost, after a compile at the start of each collecting process "
        "(1-2 min with a cold cache); agrees with eager to float rounding, not bit for bit",
    )
    run_dir: str = "runs/baseline"
    checkpoint_every: int = Field(100_000, description="env steps between checkpoints")
    init_from: str | None = Field(None, description="checkpoint to fine-tune from (weights only)")
    eval_episodes: int = Field(0, description="episodes of the `id` set after training (0: none)")
    pipeline: bool = Field(
        False,
        description="collect each rollout in a worker process while the previous one "
        "trains (one update of policy lag; src/scorecard/trainer/collector.py): pays when the run has two "
        "cores to itself, not beside another run. The older spelling of collector: pipeline",
    )
    collector: Literal["inline", "pipeline", "ray"] | None = Field(
        None,
        description="where rollouts come from: inline (this process), pipeline (one "
        "worker process, one update ahead) or ray (Ray actors, one update ahead; see `ray`). "
        "None: pipeline if `pipeline` is true, else inline",
    )
    ray: RayConfig = Field(default_factory=RayConfig)

    @property
    def collector_kind(self) -> Literal["inline", "pipeline", "ray"]:
        return self.collector or ("pipeline" if self.pipeline else "inline")

    @model_validator(mode="after")
    def _one_collector(self) -> RunConfig:
        if self.pipeline and self.collector not in (None, "pipeline"):
            raise ValueError(f"run.pipeline is true but run.collector is {self.collector!r}: set one of them")
        return self


class MemoryConfig(_Strict):
    """The scorecard memory (paper, "Memory Augmentation" to "Memory Maintenance").

    Off by default: the baseline agent. On, the agent queries a buffer through the client SDK
    (`address`), pools the top-K scorecards into m_hat_t and feeds it to the GRU.
    """

    enabled: bool = False
    address: str = Field(
        "memory://", description="client address: memory://, embedded:PATH, http://host:port (a shared memory service)"
    )
    buffer: str = Field("train", description="buffer name (a run's seed is appended in training)")
    capacity: int = Field(512, ge=1, description="N, FIFO capacity")
    top_k: int = Field(5, ge=1, description="K retrieved scorecards")
    tau: float = Field(1.0, gt=0, description="softmax temperature over the top-K similarities")
    lookahead: int = Field(6, ge=0, description="k: an event at t_n stores h and a of t_n - k")
    top_p: float = Field(0.05, gt=0, le=1, description="fraction of rollout steps stored, by |A|")
    query: Literal["hidden", "obs", "human"] = Field(
        "hidden",
        description="query feature: h_{t-1} (paper), all observation embeddings "
        "enc(o_t), or the human encoder's crowd feature (Table IV ablations)",
    )
    proj_hidden: int = Field(128, ge=1, description="f_c hidden width (two-layer MLP)")
    proj_dim: int = Field(64, ge=1, description="f_c output: the retrieval space and key size")
    action_embed: int = Field(16, ge=1, description="E: action embedding size")
    value_embed: int = Field(8, ge=1, description="f_v output size")
    feature_dim: int = Field(32, ge=1, description="m_n size: the GRU's extra input")
    orth_coef: float = Field(0.01, ge=0, description="weight of the orthogonality loss (0: off)")
    orth_samples: int = Field(256, ge=2, description="rollout states per minibatch in L_orth")
    rekey: bool = Field(
        False, description="re-key the buffer with the new f_c after every update (beyond the paper; an ablation row)"
    )
    learning_rate: float | None = Field(
        None, gt=0, description="learning rate of f_c, f_m, f_v, E (None: the PPO rate)"
    )
    input_scale: float = Field(
        1.0,
        gt=0,
        description="m_hat is multiplied by this at the GRU input. The GRU's memory "
        "columns start at zero and gate every gradient the heads get; with Adam, a scale c "
        "acts as a c-fold learning rate for those columns alone",
    )
    column_gain: float = Field(
        0.0,
        ge=0,
        description="fine-tuning from a memoryless checkpoint: the GRU's new memory "
        "columns start at this times their fresh orthogonal init. 0 starts from exactly the "
        "baseline's behaviour, but zero columns pass no gradient back to the heads at first",
    )
    # Departures from the paper's recipe, each off by default (an ablation row of its own).
    input_norm: bool = Field(
        False,
        description="RMS-normalise m_hat at the GRU input, with a learned per-feature "
        "gain (starting at 1): its drive then compares with the observation features' whatever "
        "the scale f_m ends up at. A zero m_hat (empty buffer, context = 0) stays zero",
    )
    max_grad_norm: float | None = Field(
        None,
        gt=0,
        description="clip the memory heads' and the GRU memory columns' gradients "
        "to this norm on their own, outside the PPO global clip (None: one global clip, as in "
        "the paper). The critic dominates the global norm, so its clip shrinks the heads' "
        "gradients below Adam's eps",
    )
    adam_eps: float | None = Field(
        None,
        gt=0,
        description="Adam's eps for the memory heads' parameter group (None: the "
        "trainer's 1e-5); heads whose gradients fall below eps barely move",
    )
    signed_action: bool = Field(
        False,
        description="each scorecard also carries q_n * E[a_n], its action signed by its "
        "label (emulate at +1, avoid at -1), so m_hat holds the label-weighted action "
        "histogram. The paper's m_n is linear in the action and the label separately, and "
        "their alpha-weighted means cannot say which retrieved action went well",
    )
    learn_tau: bool = Field(
        False,
        description="learn the retrieval temperature (log tau, starting at `tau`); the "
        "service is queried with the current value",
    )
    tau_min: float = Field(0.01, gt=0, description="lower bound of a learned tau")
    site_radius: float | None = Field(
        None,
        gt=0,
        description="site memory: every entry is stored with the robot's position in "
        "the site map's frame (the simulator's `site_pose` observation, env.sim.site.enabled) "
        "and every query retrieves its top-K only among the entries within this many metres of "
        "the robot (the service's `near` filter). A query that finds none reads m_hat = 0, as "
        "with an empty buffer. None: retrieval over the whole buffer (the paper)",
    )


class TeacherConfig(_Strict):
    """Guidance by a privileged scripted teacher (beyond the paper; off by default).

    With a teacher, every rollout step also records the action that one of the simulator's
    scripted followers would take in that state (it reads the map and the true pose; the agent
    still sees only its observations): `field_follower` (cheap: one field lookup for all
    worlds), `follower` (extracts a path per world and step, ~100x dearer) or `lookahead` (the
    field follower that dodges people by their true future, ~11 ms per 16-world step;
    `lookahead_cv` by a constant-velocity guess instead). The PPO
    loss gains `coef` times the cross-entropy of the policy to that action. The agent acts on its own, so
    the labels come from the states it visits (on-policy distillation, as in DAgger or
    kickstarting). The weight decays linearly to `floor` over `anneal_steps`; with the default
    floor of 0 the rest of the run is plain PPO. `clear_radius` and `lost_after` restrict the
    labels to some states (away from people; when the robot has stopped closing in on the goal).
    """

    kind: Literal["none", "follower", "field_follower", "lookahead", "lookahead_cv"] = "none"
    coef: float = Field(1.0, ge=0, description="initial weight of the teacher cross-entropy")
    anneal_steps: int | None = Field(
        None,
        ge=1,
        description="env steps over which the weight falls linearly to `floor` (None: constant for the whole run)",
    )
    floor: float = Field(
        0.0, ge=0, description="the annealed weight never falls below this (0: plain PPO once annealed)"
    )
    clear_radius: float | None = Field(
        None,
        gt=0,
        description="label only the states with nobody within this many metres "
        "(None: every state); with a follower that ignores people, near them the reward alone decides",
    )

    lost_after: int | None = Field(
        None,
        ge=1,
        description="label only the states in which the robot has not come 0.1 m "
        "closer to the goal (geodesic) than its best of the episode for this many decisions "
        "(None: every state): the teacher shows the way back, the reward decides the rest",
    )

    @model_validator(mode="after")
    def _floor_below_coef(self) -> TeacherConfig:
        if self.floor > self.coef:
            raise ValueError(f"teacher.floor ({self.floor}) must not exceed teacher.coef ({self.coef})")
        return self

    def weight_at(self, step: int) -> float:
        if self.kind == "none":
            return 0.0
        if self.anneal_steps is None:
            return self.coef
        return max(self.floor, self.coef * max(0.0, 1.0 - step / self.anneal_steps))


class TrainConfig(_Strict):
    agent: AgentConfig = Field(default_factory=AgentConfig)
    ppo: PPOConfig = Field(default_factory=PPOConfig)
    env: EnvConfig = Field(default_factory=EnvConfig)
    run: RunConfig = Field(default_factory=RunConfig)
    memory: MemoryConfig = Field(default_factory=MemoryConfig)
    teacher: TeacherConfig = Field(default_factory=TeacherConfig)

    @model_validator(mode="after")
    def _memory_input(self) -> TrainConfig:
        # The memory feature is the GRU's extra input: its size follows the memory config.
        if self.memory.enabled:
            extra = self.agent.extra_features
            if extra not in (0, self.memory.feature_dim):
                raise ValueError(
                    f"agent.extra_features={extra} but memory.feature_dim="
                    f"{self.memory.feature_dim}: leave extra_features at 0"
                )
            self.agent.extra_features = self.memory.feature_dim
            if self.memory.lookahead > self.ppo.hidden_history:
                raise ValueError("memory.lookahead must not exceed ppo.hidden_history")
            if self.memory.site_radius is not None and self.run.collector_kind == "ray":
                # SiteRegions numbers the worlds of one process: two actors' would collide.
                raise ValueError(
                    "site memory (memory.site_radius) trains with run.collector "
                    "inline or pipeline, not ray: every actor would number its "
                    "worlds' sites from 0, and their regions would collide"
                )
        return self

    @model_validator(mode="after")
    def _worlds_per_worker(self) -> TrainConfig:
        if self.run.collector_kind == "ray" and self.ppo.num_envs % self.run.ray.workers:
            raise ValueError(
                f"ppo.num_envs={self.ppo.num_envs} does not split evenly over run.ray.workers={self.run.ray.workers}"
            )
        return self


def load_config(path: str | Path | None, overrides: list[str] | None = None) -> TrainConfig:
    """Read a YAML/TOML file (or defaults) and apply `section.key=value` overrides."""
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        text = p.read_text()
        data = tomllib.loads(text) if p.suffix == ".toml" else (yaml.safe_load(text) or {})
    for item in overrides or []:
        key, _, raw = item.partition("=")
        if not _:
            raise ValueError(f"override {item!r} is not key=value")
        node = data
        *parents, leaf = key.strip().split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = yaml.safe_load(raw)  # "3" -> 3, "true" -> True, "[1,2]" -> list
    return TrainConfig.model_validate(data)


def dump_config(cfg: TrainConfig, path: str | Path) -> None:
    Path(path).write_text(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))
