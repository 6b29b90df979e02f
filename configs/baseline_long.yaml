# Session 5, issue 4: the shipped baseline fails by getting lost on long episodes (start ~9.7 m
# from the goal, ~30 m driven, ~0.5 m of progress; checkpoints/README.md). This stage fine-tunes
# it on long, non-straight start/goal pairs only, with a longer discount horizon, at the
# baseline's last-stage density and STOP cost. Run twice in a row: --init-from
# checkpoints/baseline/model.pt, then from the first run's model.pt with --seed 6
# (checkpoints/baseline_long/). Without the longer horizon (--set ppo.gamma=0.99) it does not help.
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 1_200_000
  gamma: 0.995               # a 200-decision horizon; 0.99 (100) in the earlier stages
  learning_rate: 2.5e-4
  anneal_lr: true
  update_epochs: 4
  num_minibatches: 2
  clip_coef: 0.2
  clip_vloss: false
  ent_coef: 0.01
  vf_coef: 0.5
  max_grad_norm: 0.5
env:
  failed_stop_penalty: 2.0
  failed_stop_penalty_per_m: 1.0
  sim:
    geodesic_range: [6.0, 12.0]
    min_geodesic_ratio: 1.3
  curriculum:
    - {name: long, steps: 1_200_000, rho_max: 0.2}
run:
  seed: 5
  torch_threads: 1
  run_dir: runs/baseline_long
  checkpoint_every: 200_000
