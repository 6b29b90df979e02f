# Session 8, issue 4: the teacher fine-tune (configs/teacher_finetune.yaml) reaches 93% on `id`
# but touches people more often per decision than stage 4 (12.0 against 8.1 per 100 decisions:
# it learned the follower's habit of driving through). This stage adds the proximity cost
# (0.05 per decision at contact, falling to 0 at a 0.5 m gap) and keeps a weaker teacher, its
# weight falling from 0.3 to 0 over the run, so navigation is held while the reward shapes
# avoidance. Run with --init-from runs/.../teacher_finetune/model.pt.
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 1_200_000
  gamma: 0.995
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
    proximity_cost: 0.05
  curriculum:
    - {name: long, steps: 1_200_000, rho_max: 0.2}
teacher:
  kind: field_follower
  coef: 0.3
  anneal_steps: 1_200_000
run:
  seed: 23
  torch_threads: 1
  run_dir: runs/teacher_prox
  checkpoint_every: 200_000
