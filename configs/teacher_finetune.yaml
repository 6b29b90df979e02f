# Session 8, issue 4: checkpoints/baseline_long/stage4 fine-tuned with the scripted field follower
# as a teacher (TeacherConfig), on stage 4's long start/goal pairs and horizon: its failures are
# time-outs in which it gets lost. The teacher's weight falls from 1 to 0 over the first 800k
# steps; the last 400k are plain PPO. Run with --init-from checkpoints/baseline_long/stage4/model.pt.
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
  curriculum:
    - {name: long, steps: 1_200_000, rho_max: 0.2}
teacher:
  kind: field_follower
  coef: 1.0
  anneal_steps: 800_000
run:
  seed: 22
  torch_threads: 1
  run_dir: runs/teacher_finetune
  checkpoint_every: 200_000
