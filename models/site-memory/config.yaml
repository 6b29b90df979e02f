agent:
  hidden_size: 128
  scan_channels:
  - 16
  - 32
  - 32
  scan_features: 128
  scan_max_range: 8.0
  goal_features: 32
  odom_features: 32
  action_embed: 16
  human_dim: 32
  human_heads: 2
  human_features: 64
  extra_features: 32
  num_actions: 29
  stop_action: 0
  stop_logit_init: -2.0
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 150000
  learning_rate: 0.0001
  anneal_lr: true
  gamma: 0.99
  gae_lambda: 0.95
  update_epochs: 4
  num_minibatches: 2
  bptt_len: null
  norm_adv: true
  clip_coef: 0.2
  clip_vloss: false
  ent_coef: 0.005
  vf_coef: 0.5
  max_grad_norm: 0.5
  hidden_history: 8
env:
  sim:
    map_repeat: 6
    site:
      enabled: true
  curriculum:
  - name: final
    steps: 150000
    rho_max: 0.2
    rho_max_end: null
    allow_stop: true
  failed_stop_penalty: 2.0
  failed_stop_penalty_per_m: 1.0
run:
  seed: 1
  torch_threads: 1
  sim_threads: 1
  sim_prefetch: false
  compile_acting: false
  run_dir: runs/site_memory/seed1
  checkpoint_every: 50000
  init_from: checkpoints/memory_signal/seed1/model.pt
  eval_episodes: 0
  pipeline: false
  collector: null
  ray:
    address: null
    workers: 1
    cpus_per_worker: 1.0
    max_restarts: 3
memory:
  enabled: true
  address: memory://
  buffer: train
  capacity: 512
  top_k: 5
  tau: 1.0
  lookahead: 6
  top_p: 0.05
  query: obs
  proj_hidden: 128
  proj_dim: 64
  action_embed: 16
  value_embed: 8
  feature_dim: 32
  orth_coef: 1.0
  orth_samples: 256
  rekey: false
  learning_rate: 0.0003
  input_scale: 1.0
  column_gain: 1.0
  input_norm: true
  max_grad_norm: null
  adam_eps: null
  signed_action: true
  learn_tau: false
  tau_min: 0.01
  site_radius: 2.0
teacher:
  kind: none
  coef: 1.0
  anneal_steps: null
  floor: 0.0
  clear_radius: null
  lost_after: null
