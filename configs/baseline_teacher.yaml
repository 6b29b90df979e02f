# The navigator release model (models/navigator): the baseline recipe from scratch with the
# simulator's scripted field follower as a teacher (src/scorecard/trainer/config.py, TeacherConfig): PPO plus the cross-entropy of the policy to the
# follower's action in every state the agent visits, its weight falling from 1 to 0 over the
# first 1.6M steps; the last 0.8M steps are plain PPO. The agent still observes only LiDAR, goal,
# odometry, people and its last action. No navigator warm-up without STOP: the teacher shows
# where to stop. The failed-STOP cost of the baseline's last stage from the start.
agent:
  hidden_size: 128
ppo:
  num_envs: 16
  num_steps: 128
  total_steps: 2_400_000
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
    - {name: nocrowd, steps: 400_000, rho_max: 0.0}
    - {name: ramp, steps: 1_000_000, rho_max: 0.05, rho_max_end: 0.2}
    - {name: final, steps: 1_000_000, rho_max: 0.2}
teacher:
  kind: field_follower
  coef: 1.0
  anneal_steps: 1_600_000
run:
  seed: 21
  torch_threads: 1
  run_dir: runs/baseline_teacher
  checkpoint_every: 200_000
