# The memory probe's agent (src/scorecard/studies/probe.py, src/scorecard/studies/probe_env.py): a small PPO-GRU
# agent with the scorecard memory, trained from scratch on the probe env, where only the memory
# holds the answer. The memory settings are the paper's (configs/memory.yaml) except where the
# probe needs its own sizes: k = 0 (the probe's outcome is the decision's own reward), half of
# the steps stored so that each of the 32 maps has scorecards, N = one rollout's entries, and
# gamma = 0 (each decision is scored alone, so its label Q_bar = tanh(r) says how it went).
# Departures from the paper's memory recipe are --set overrides (studies/memory_probe.py).
agent:
  hidden_size: 32
  scan_channels: [4, 8, 8]
  scan_features: 16
  goal_features: 16
  odom_features: 8
  action_embed: 4
  human_dim: 8
  human_features: 8
  num_actions: 2
  stop_logit_init: 0.0       # the probe has no STOP
ppo:
  num_envs: 16
  num_steps: 32
  total_steps: 61_440
  learning_rate: 1.0e-3
  anneal_lr: true
  gamma: 0.0
  update_epochs: 4
  num_minibatches: 2
  clip_vloss: false
  ent_coef: 0.05
  max_grad_norm: 0.5
memory:
  enabled: true
  capacity: 256
  top_k: 5
  tau: 1.0
  lookahead: 0
  top_p: 0.5
  query: hidden
  proj_hidden: 32
  proj_dim: 16
  feature_dim: 8
  orth_coef: 0.01
run:
  seed: 1
  torch_threads: 1
  run_dir: runs/memory_probe/seed1
  checkpoint_every: 1_000_000
