# PPO-GRU baseline (no explicit memory): the agent behind Table I.
# Recipe: navigator pre-training without crowd (first without the STOP action), then the paper's density curriculum
# (rho_max 0.05 -> 0.2, per-episode density ~ U[0, rho_max]), then a stage at rho_max = 0.2.
agent:
  hidden_size: 128
  extra_features: 0          # the memory feature m_hat_t plugs in here (configs/memory.yaml)
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 2_500_000
  learning_rate: 2.5e-4      # Habitat DD-PPO defaults from here on
  anneal_lr: true
  gamma: 0.99
  gae_lambda: 0.95
  update_epochs: 4          # DD-PPO uses 2; we are sample-limited (the simulator is the cost)
  num_minibatches: 2
  clip_coef: 0.2
  clip_vloss: false          # returns reach ~15: a 0.2 value clip would stall the critic
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
env:
  failed_stop_penalty: 2.0   # STOP away from the goal costs 2 (training only; see README)
  sim: {}                    # SimConfig defaults (500-step budget, second-order dynamics)
  curriculum:
    - {name: nav, steps: 400_000, rho_max: 0.0, allow_stop: false}   # navigator warm-up
    - {name: nocrowd, steps: 300_000, rho_max: 0.0}
    - {name: ramp, steps: 1_000_000, rho_max: 0.05, rho_max_end: 0.2}
    - {name: final, steps: 800_000, rho_max: 0.2}
run:
  seed: 1
  torch_threads: 1
  run_dir: runs/baseline
  checkpoint_every: 200_000
