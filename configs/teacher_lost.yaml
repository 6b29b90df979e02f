# Session 11, issue 4: checkpoints/teacher/stage1 fine-tuned with a teacher that speaks only when
# the robot is lost. On the first 500 `id` episodes stage1's extra contacts over the geodesic
# follower sit almost all in the episodes it fails (time-outs: pushed off its route by the crowd,
# it wanders ~100 m and makes no progress), while on the episodes both succeed the two are even
# (`scorecard compare ... --by-outcome`). So the teacher (the field follower) labels only the
# states in which the robot has not come 0.1 m closer to the goal than its best of the episode
# for 20 decisions (`teacher.lost_after`), with a constant weight; elsewhere the agent learns
# from the reward alone. Run with --init-from checkpoints/teacher/stage1/model.pt.
# Result: time-outs doubled (30 -> 61-72 of 500 `id` episodes, four variants), while the same run
# with `--set teacher.kind=none` kept stage1's; checkpoints/README.md, "Sessions 10-11".
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 800_000
  learning_rate: 2.5e-4
  anneal_lr: true
  gamma: 0.99
  gae_lambda: 0.95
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
  sim: {}
  curriculum:
    - {name: final, steps: 800_000, rho_max: 0.2}
teacher:
  kind: field_follower
  coef: 0.5
  lost_after: 20
run:
  seed: 61
  torch_threads: 1
  run_dir: runs/teacher_lost
  checkpoint_every: 200_000
